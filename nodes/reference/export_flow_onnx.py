#!/usr/bin/env python3
"""Exports one DAJI-Flow velocity evaluation v(X_s, s, C) to ONNX, built op by op with
`onnx.helper` from a model's safetensors, following the same equations as daji_flow_ref.py
(written from the paper and the tensor-name contract, not from the Rust code). Used by
`daji bench flow` to measure ONNX Runtime against candle on the same weights.

  export_flow_onnx.py MANIFEST OUT.onnx

Inputs: x [chunk_len, d_z], s [1] (flow time), c [L, d_text] (text + history tokens).
Output: v [chunk_len, d_z].
"""
import math
import os
import sys

sys.path.insert(0, os.path.dirname(__file__))
from daji_act_ref import read_safetensors  # noqa: E402

import numpy as np  # noqa: E402
import onnx  # noqa: E402
import tomllib  # noqa: E402
from onnx import TensorProto, helper, numpy_helper  # noqa: E402


class G:
    def __init__(self, w):
        self.w = w
        self.nodes = []
        self.inits = {}
        self.n = 0

    def const(self, name, arr):
        if name not in self.inits:
            self.inits[name] = numpy_helper.from_array(np.ascontiguousarray(arr), name)
        return name

    def op(self, kind, inputs, **attrs):
        self.n += 1
        out = f"t{self.n}"
        self.nodes.append(helper.make_node(kind, inputs, [out], **attrs))
        return out

    def lin(self, name, x):
        w = self.const(name + ".weight", self.w[name + ".weight"].astype(np.float32))
        b = self.const(name + ".bias", self.w[name + ".bias"].astype(np.float32))
        return self.op("Gemm", [x, w, b], transB=1)

    def ln(self, x, width, eps):
        ones = self.const(f"ones{width}", np.ones(width, np.float32))
        zeros = self.const(f"zeros{width}", np.zeros(width, np.float32))
        return self.op("LayerNormalization", [x, ones, zeros], axis=-1, epsilon=eps)

    def silu(self, x):
        return self.op("Mul", [x, self.op("Sigmoid", [x])])

    def gelu(self, x):
        return self.op("Gelu", [x], approximate="tanh")

    def adaln(self, h, sh, sc, width, eps):
        one = self.const("one", np.ones(1, np.float32))
        return self.op("Add", [self.op("Mul", [self.ln(h, width, eps), self.op("Add", [sc, one])]), sh])


def export(manifest, out):
    with open(manifest, "rb") as f:
        m = tomllib.load(f)
    a = m["arch"]
    w = read_safetensors(os.path.join(os.path.dirname(manifest), m["weights"]))
    g = G(w)
    W, H, eps = a["width"], a["heads"], a["ln_eps"]
    dh = W // H

    # Flow-time embedding: t = t_mlp.2(SiLU(t_mlp.0([cos; sin](time_scale * s * freqs)))).
    half = a["time_dim"] // 2
    freqs = np.exp(-math.log(10000.0) * np.arange(half) / half).astype(np.float32)
    ang = g.op("Mul", ["s", g.const("freqs", (a["time_scale"] * freqs).astype(np.float32))])
    feats = g.op("Unsqueeze", [g.op("Concat", [g.op("Cos", [ang]), g.op("Sin", [ang])], axis=0),
                               g.const("axis0", np.array([0], np.int64))])
    t = g.lin("dit.t_mlp.2", g.silu(g.lin("dit.t_mlp.0", feats)))
    st = g.silu(t)

    def attn(p, x, src, n_src_is_x):
        q = g.op("Transpose", [g.op("Reshape", [g.lin(p + ".q", x), g.const("shq", np.array([-1, H, dh], np.int64))])], perm=[1, 0, 2])
        k = g.op("Transpose", [g.op("Reshape", [g.lin(p + ".k", src), g.const("shq", np.array([-1, H, dh], np.int64))])], perm=[1, 2, 0])
        v = g.op("Transpose", [g.op("Reshape", [g.lin(p + ".v", src), g.const("shq", np.array([-1, H, dh], np.int64))])], perm=[1, 0, 2])
        s = g.op("Mul", [g.op("MatMul", [q, k]), g.const("scale", np.array([1.0 / math.sqrt(dh)], np.float32))])
        y = g.op("MatMul", [g.op("Softmax", [s], axis=-1), v])
        y = g.op("Reshape", [g.op("Transpose", [y], perm=[1, 0, 2]), g.const("shw", np.array([-1, W], np.int64))])
        return g.lin(p + ".o", y)

    h = g.op("Concat", [g.const("dit.queries", w["dit.queries"].astype(np.float32)),
                        g.op("Add", [g.lin("dit.x_in", "x"), g.const("dit.lat_pos", w["dit.lat_pos"].astype(np.float32))])], axis=0)
    for b in range(a["blocks"]):
        p = f"dit.blocks.{b}"
        parts = g.nodes.append(helper.make_node(
            "Split", [g.lin(p + ".mod", st)], [f"{p}.m{i}" for i in range(9)], axis=1, num_outputs=9)) or [f"{p}.m{i}" for i in range(9)]
        n = g.adaln(h, parts[0], parts[1], W, eps)
        h = g.op("Add", [h, g.op("Mul", [parts[2], attn(p + ".self_attn", n, n, True)])])
        n = g.adaln(h, parts[3], parts[4], W, eps)
        h = g.op("Add", [h, g.op("Mul", [parts[5], attn(p + ".cross_attn", n, "c", False)])])
        n = g.adaln(h, parts[6], parts[7], W, eps)
        h = g.op("Add", [h, g.op("Mul", [parts[8], g.lin(p + ".fc2", g.gelu(g.lin(p + ".fc1", n)))])])
    g.nodes.append(helper.make_node("Split", [g.lin("dit.final_mod", st)], ["fm.sh", "fm.sc"], axis=1, num_outputs=2))
    lat = g.op("Slice", [h, g.const("q0", np.array([a["n_query"]], np.int64)), g.const("qend", np.array([1 << 30], np.int64)), g.const("axis0", np.array([0], np.int64))])
    y = g.adaln(lat, "fm.sh", "fm.sc", W, eps)
    n_out = len(a["out_hidden"]) + 1
    for k in range(n_out):
        y = g.lin(f"dit.out.{k}", y)
        if k < n_out - 1:
            y = g.gelu(y)
    g.nodes.append(helper.make_node("Identity", [y], ["v"]))
    graph = helper.make_graph(
        g.nodes,
        "daji_flow_velocity",
        [
            helper.make_tensor_value_info("x", TensorProto.FLOAT, [a["chunk_len"], a["d_z"]]),
            helper.make_tensor_value_info("s", TensorProto.FLOAT, [1]),
            helper.make_tensor_value_info("c", TensorProto.FLOAT, ["L", a["d_text"]]),
        ],
        [helper.make_tensor_value_info("v", TensorProto.FLOAT, [a["chunk_len"], a["d_z"]])],
        initializer=list(g.inits.values()),
    )
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 20)])
    model.ir_version = 9
    onnx.checker.check_model(model)
    onnx.save(model, out)


if __name__ == "__main__":
    if len(sys.argv) != 3:
        sys.exit(__doc__)
    export(sys.argv[1], sys.argv[2])
