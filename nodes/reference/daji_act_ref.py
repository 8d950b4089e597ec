#!/usr/bin/env python3
"""Independent numpy reference of the DAJI-Act network (paper Sec. 3.2, Appendix B).

Written from the paper's formulas and the tensor-name contract in the manifest, not from the
Rust code, so the golden-vector tests compare two implementations:

  E_prop: Linear-ELU stack over the 812-D observation, normalised first as
          (o - obs_norm.mean) / obs_norm.std when the weights file has those tensors.
  E_ref:  Linear-ELU stack over o_ref, then a head to (mu, log sigma^2).
  Denoiser (x0-parameterised, AdaLN): emb = t_mlp(sinusoid(tau)) + c_proj(c); s = SiLU(emb);
    h = x_in(x); per block: shift, scale, gate = mod(s);
    h = h + gate * fc2(SiLU(fc1(LN(h) * (1 + scale) + shift)));
    final: shift, scale = final_mod(s); x0 = out(LN(h) * (1 + scale) + shift).
  Cosine schedule: abar(tau) = f(tau)/f(0), f(tau) = cos^2(((tau/T) + 0.008)/1.008 * pi/2).
  DDIM (eta = 0): eps = (x - sqrt(abar) x0)/sqrt(1 - abar); x' = sqrt(abar') x0 + sqrt(1 - abar') eps.

Usage:
  daji_act_ref.py golden MANIFEST INPUTS OUT     # outputs for the inputs (safetensors)
  daji_act_ref.py bench MANIFEST INPUTS N        # p50/p99 of a tick, single thread
"""
import json
import math
import os
import struct
import sys
import time

# Single-threaded BLAS for a fair per-tick comparison (set before numpy loads).
for var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(var, "1")

import numpy as np  # noqa: E402

try:
    import tomllib  # Python >= 3.11
except ImportError:  # pragma: no cover
    tomllib = None


def read_safetensors(path):
    with open(path, "rb") as f:
        data = f.read()
    (n,) = struct.unpack("<Q", data[:8])
    header = json.loads(data[8 : 8 + n])
    base = 8 + n
    out = {}
    for name, meta in header.items():
        if name == "__metadata__":
            continue
        if meta["dtype"] != "F32":
            raise ValueError(f"{path}: {name} is {meta['dtype']}, expected F32")
        a, b = meta["data_offsets"]
        out[name] = np.frombuffer(data[base + a : base + b], dtype="<f4").reshape(meta["shape"])
    return out


def write_safetensors(path, tensors):
    header = {}
    blobs = []
    offset = 0
    for name, arr in tensors.items():
        raw = np.ascontiguousarray(arr, dtype="<f4").tobytes()
        header[name] = {"dtype": "F32", "shape": list(arr.shape), "data_offsets": [offset, offset + len(raw)]}
        blobs.append(raw)
        offset += len(raw)
    h = json.dumps(header).encode()
    h += b" " * ((8 - len(h) % 8) % 8)
    with open(path, "wb") as f:
        f.write(struct.pack("<Q", len(h)))
        f.write(h)
        for b in blobs:
            f.write(b)


class Net:
    def __init__(self, manifest_path):
        with open(manifest_path, "rb") as f:
            self.m = tomllib.load(f)
        a = self.m["arch"]
        self.a = a
        w = read_safetensors(os.path.join(os.path.dirname(manifest_path), self.m["weights"]))
        self.w = {k: v.astype(np.float32) for k, v in w.items()}
        self.T = a["diffusion_steps"]
        self.eps = a["ln_eps"]

    def lin(self, name, x):
        return self.w[name + ".weight"] @ x + self.w[name + ".bias"]

    @staticmethod
    def elu(x):
        return np.where(x > 0, x, np.expm1(np.minimum(x, 0)))

    @staticmethod
    def silu(x):
        return x / (1.0 + np.exp(-x))

    def ln(self, x):
        mu = x.mean()
        var = ((x - mu) ** 2).mean()
        return (x - mu) / np.sqrt(var + self.eps)

    def e_prop(self, obs):
        h = obs
        if "obs_norm.mean" in self.w:
            h = (obs - self.w["obs_norm.mean"]) / self.w["obs_norm.std"]
        for k in range(len(self.a["prop_hidden"])):
            h = self.elu(self.lin(f"e_prop.{k}", h))
        return h

    def e_ref(self, o_ref):
        h = o_ref
        for k in range(len(self.a["ref_hidden"])):
            h = self.elu(self.lin(f"e_ref.{k}", h))
        out = self.lin("e_ref.head", h)
        d = self.a["d_z"]
        return out[:d], out[d:]

    def sinusoid(self, tau):
        half = self.a["time_dim"] // 2
        freqs = np.exp(-math.log(10000.0) * np.arange(half, dtype=np.float64) / half)
        ang = tau * freqs
        return np.concatenate([np.cos(ang), np.sin(ang)]).astype(np.float32)

    def denoise(self, x, tau, c):
        t = self.lin("den.t_mlp.2", self.silu(self.lin("den.t_mlp.0", self.sinusoid(tau))))
        s = self.silu(t + self.lin("den.c_proj", c))
        W = self.a["width"]
        h = self.lin("den.x_in", x)
        for b in range(self.a["blocks"]):
            m = self.lin(f"den.blocks.{b}.mod", s)
            shift, scale, gate = m[:W], m[W : 2 * W], m[2 * W :]
            n = self.ln(h) * (1 + scale) + shift
            h = h + gate * self.lin(f"den.blocks.{b}.fc2", self.silu(self.lin(f"den.blocks.{b}.fc1", n)))
        m = self.lin("den.final_mod", s)
        n = self.ln(h) * (1 + m[W:]) + m[:W]
        return self.lin("den.out", n)

    def alpha_bar(self, tau):
        f = lambda t: math.cos(((t / self.T) + 0.008) / 1.008 * math.pi / 2) ** 2
        return f(tau) / f(0)

    def steps(self):
        n = self.a["sampling_steps"]
        return [int(round(self.T * (n - k) / n)) for k in range(n)]

    def decode(self, feat, z, noise):
        c = np.concatenate([feat, z[: self.a["d_z"]]])
        x = noise.astype(np.float32)
        taus = self.steps() + [0]
        for tau, nxt in zip(taus[:-1], taus[1:]):
            x0 = self.denoise(x, float(tau), c)
            ab, abn = self.alpha_bar(tau), self.alpha_bar(nxt)
            eps = (x.astype(np.float64) - math.sqrt(ab) * x0) / math.sqrt(1 - ab)
            x = (math.sqrt(abn) * x0 + math.sqrt(max(0.0, 1 - abn)) * eps).astype(np.float32)
        return x

    def targets(self, action):
        r = self.m["robot"]
        clip = r["action_clip"]
        return np.asarray(r["default_q"], np.float32) + np.asarray(r["action_scale"], np.float32) * np.clip(action, -clip, clip)


def golden(manifest, inputs, out):
    net = Net(manifest)
    x = read_safetensors(inputs)
    feat = net.e_prop(x["obs"])
    mu, logvar = net.e_ref(x["o_ref"])
    tau = float(x["tau"][0])
    res = {
        "e_prop": feat,
        "e_ref_mu": mu,
        "e_ref_logvar": logvar,
        "denoise": net.denoise(x["x_tau"], tau, np.concatenate([feat, x["z"]])),
        "decode": net.decode(feat, x["z"], x["noise"]),
        "alpha_bar": np.array([net.alpha_bar(t) for t in range(net.T + 1)], np.float32),
    }
    write_safetensors(out, res)


def bench(manifest, inputs, n):
    net = Net(manifest)
    x = read_safetensors(inputs)
    times = []
    for _ in range(n):
        t0 = time.perf_counter_ns()
        feat = net.e_prop(x["obs"])
        q = net.targets(net.decode(feat, x["z"], x["noise"]))
        times.append(time.perf_counter_ns() - t0)
    assert np.all(np.isfinite(q))
    times.sort()
    pct = lambda p: times[min(len(times) - 1, int(p * len(times)))]
    print(json.dumps({"p50_ns": pct(0.5), "p99_ns": pct(0.99), "max_ns": times[-1], "n": n, "numpy": np.__version__}))


if __name__ == "__main__":
    if len(sys.argv) == 5 and sys.argv[1] == "golden":
        golden(sys.argv[2], sys.argv[3], sys.argv[4])
    elif len(sys.argv) == 5 and sys.argv[1] == "bench":
        bench(sys.argv[2], sys.argv[3], int(sys.argv[4]))
    else:
        sys.exit(__doc__)
