#!/usr/bin/env python3
"""Independent numpy reference of the DAJI-Flow generator (paper Sec. 3.3, Appendix B).

Written from the paper and the tensor-name contract, not from the Rust code:

  E_obs(Z) = LayerNorm(fc2(GELU(fc1(Z))) + pos[120 - L:120])        (affine LayerNorm)
  C = [H_text; E_obs(Z)]
  tokens = [queries (32); x_in(X) + lat_pos (15)]
  t = t_mlp.2(SiLU(t_mlp.0(sinusoid(1000 s))))
  with arch.text_pool: t += text_mlp.2(SiLU(text_mlp.0(p))), p = mean of H_text over its
    tokens divided by its root mean square
  per block: 9 modulation vectors = mod(SiLU(t));
    h += g1 * SelfAttn(AdaLN(h; sh1, sc1))
    h += g2 * CrossAttn(AdaLN(h; sh2, sc2), C)
    h += g3 * fc2(GELU(fc1(AdaLN(h; sh3, sc3))))
  AdaLN(h; sh, sc) = LN(h) * (1 + sc) + sh            (LN without affine)
  v = out MLP(AdaLN(h[32:]; final_mod(SiLU(t))))      (GELU between layers)
  sample: X = noise; X += v(X, k / M) / M for k in 0..M

Usage: daji_flow_ref.py golden MANIFEST INPUTS OUT
"""
import math
import os
import sys

sys.path.insert(0, os.path.dirname(__file__))
from daji_act_ref import read_safetensors, write_safetensors  # noqa: E402  (file I/O only)

import numpy as np  # noqa: E402
import tomllib  # noqa: E402

def gelu(x):
    # tanh approximation, as DiT's MLP
    return 0.5 * x * (1.0 + np.tanh(math.sqrt(2.0 / math.pi) * (x + 0.044715 * x**3)))


def silu(x):
    return x / (1.0 + np.exp(-x))


class Flow:
    def __init__(self, manifest):
        with open(manifest, "rb") as f:
            self.m = tomllib.load(f)
        self.a = self.m["arch"]
        self.w = read_safetensors(os.path.join(os.path.dirname(manifest), self.m["weights"]))
        self.eps = self.a["ln_eps"]

    def lin(self, name, x):
        return x @ self.w[name + ".weight"].T + self.w[name + ".bias"]

    def ln(self, x):
        mu = x.mean(-1, keepdims=True)
        var = ((x - mu) ** 2).mean(-1, keepdims=True)
        return (x - mu) / np.sqrt(var + self.eps)

    def e_obs(self, z):
        L = min(z.shape[0], self.a["max_obs"])
        z = z[-L:]
        h = self.lin("e_obs.fc2", gelu(self.lin("e_obs.fc1", z)))
        h = h + self.w["e_obs.pos"][self.a["max_obs"] - L :]
        return self.ln(h) * self.w["e_obs.ln.weight"] + self.w["e_obs.ln.bias"]

    def attn(self, p, x, src):
        H = self.a["heads"]
        n, w = x.shape
        dh = w // H
        q = self.lin(p + ".q", x).reshape(n, H, dh).transpose(1, 0, 2)
        k = self.lin(p + ".k", src).reshape(src.shape[0], H, dh).transpose(1, 0, 2)
        v = self.lin(p + ".v", src).reshape(src.shape[0], H, dh).transpose(1, 0, 2)
        s = q @ k.transpose(0, 2, 1) / math.sqrt(dh)
        s = np.exp(s - s.max(-1, keepdims=True))
        s = s / s.sum(-1, keepdims=True)
        y = (s @ v).transpose(1, 0, 2).reshape(n, w)
        return self.lin(p + ".o", y)

    def text_embedding(self, h_text):
        if not self.a.get("text_pool", False):
            return None
        p = h_text.mean(0, keepdims=True)
        p = p / np.sqrt((p**2).mean(-1, keepdims=True) + 1e-12)
        return self.lin("dit.text_mlp.2", silu(self.lin("dit.text_mlp.0", p)))

    def velocity(self, x, s, c, g=None):
        a = self.a
        W = a["width"]
        half = a["time_dim"] // 2
        freqs = np.exp(-math.log(10000.0) * np.arange(half) / half)
        ang = a["time_scale"] * s * freqs
        feats = np.concatenate([np.cos(ang), np.sin(ang)]).astype(np.float32)[None, :]
        t = self.lin("dit.t_mlp.2", silu(self.lin("dit.t_mlp.0", feats)))
        if g is not None:
            t = t + g
        st = silu(t)
        h = np.concatenate([self.w["dit.queries"], self.lin("dit.x_in", x) + self.w["dit.lat_pos"]], 0)
        for b in range(a["blocks"]):
            p = f"dit.blocks.{b}"
            m = self.lin(p + ".mod", st)[0]
            part = [m[i * W : (i + 1) * W] for i in range(9)]
            n = self.ln(h) * (1 + part[1]) + part[0]
            h = h + part[2] * self.attn(p + ".self_attn", n, n)
            n = self.ln(h) * (1 + part[4]) + part[3]
            h = h + part[5] * self.attn(p + ".cross_attn", n, c)
            n = self.ln(h) * (1 + part[7]) + part[6]
            h = h + part[8] * self.lin(p + ".fc2", gelu(self.lin(p + ".fc1", n)))
        m = self.lin("dit.final_mod", st)[0]
        y = self.ln(h[a["n_query"] :]) * (1 + m[W:]) + m[:W]
        n_out = len(a["out_hidden"]) + 1
        for k in range(n_out):
            y = self.lin(f"dit.out.{k}", y)
            if k < n_out - 1:
                y = gelu(y)
        return y

    def sample(self, noise, c, g=None):
        M = self.a["euler_steps"]
        x = noise
        for k in range(M):
            x = x + self.velocity(x, k / M, c, g) / M
        return x


def golden(manifest, inputs, out):
    f = Flow(manifest)
    x = read_safetensors(inputs)
    h_obs = f.e_obs(x["hist"])
    c = np.concatenate([x["h_text"], h_obs], 0)
    g = f.text_embedding(x["h_text"])
    write_safetensors(
        out,
        {
            "e_obs": h_obs,
            "velocity": f.velocity(x["x"], float(x["s"][0]), c, g),
            "sample": f.sample(x["noise"], c, g),
        },
    )


if __name__ == "__main__":
    if len(sys.argv) == 5 and sys.argv[1] == "golden":
        golden(sys.argv[2], sys.argv[3], sys.argv[4])
    else:
        sys.exit(__doc__)
