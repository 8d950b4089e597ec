"""An independent all-MiniLM-L6-v2 in numpy: reads model.safetensors and vocab.txt itself
(its own safetensors parser, greedy WordPiece for lower-case words, BERT with erf GELU),
then mean-pools and normalises as sentence-transformers' modules.json says. Prints one JSON
line per phrase given on the command line: {"text", "tokens", "embedding"}.

    python3 nodes/reference/minilm_ref.py MODEL_DIR "walk forward" "reverse slowly"
"""

import json
import math
import struct
import sys

import numpy as np


def load(model_dir):
    raw = open(f"{model_dir}/model.safetensors", "rb").read()
    (n,) = struct.unpack("<Q", raw[:8])
    header = json.loads(raw[8 : 8 + n])
    weights = {}
    for k, v in header.items():
        if k == "__metadata__" or v["dtype"] != "F32":
            continue
        a, b = v["data_offsets"]
        weights[k] = np.frombuffer(raw[8 + n + a : 8 + n + b], dtype=np.float32).reshape(v["shape"])
    vocab = {w.strip(): i for i, w in enumerate(open(f"{model_dir}/vocab.txt", encoding="utf-8"))}
    return weights, vocab


def tokens(vocab, text):
    ids = [vocab["[CLS]"]]
    for word in text.lower().split():
        start = 0
        while start < len(word):
            for end in range(len(word), start, -1):
                piece = word[start:end] if start == 0 else "##" + word[start:end]
                if piece in vocab:
                    ids.append(vocab[piece])
                    start = end
                    break
            else:
                raise SystemExit(f"no WordPiece for {word!r}")
    ids.append(vocab["[SEP]"])
    return ids


def layer_norm(x, g, b, eps=1e-12):
    m = x.mean(-1, keepdims=True)
    v = ((x - m) ** 2).mean(-1, keepdims=True)
    return (x - m) / np.sqrt(v + eps) * g + b


erf = np.vectorize(math.erf)


def embed(weights, vocab, text, layers=6, heads=12):
    ids = tokens(vocab, text)
    n = len(ids)
    w = weights
    x = (
        w["embeddings.word_embeddings.weight"][ids]
        + w["embeddings.position_embeddings.weight"][:n]
        + w["embeddings.token_type_embeddings.weight"][0]
    )
    x = layer_norm(x, w["embeddings.LayerNorm.weight"], w["embeddings.LayerNorm.bias"])
    d = x.shape[1]
    dh = d // heads
    for i in range(layers):
        p = f"encoder.layer.{i}."

        def lin(y, k):
            return y @ w[p + k + ".weight"].T + w[p + k + ".bias"]

        def split(y):
            return y.reshape(n, heads, dh).transpose(1, 0, 2)

        q = split(lin(x, "attention.self.query"))
        k = split(lin(x, "attention.self.key"))
        v = split(lin(x, "attention.self.value"))
        a = q @ k.transpose(0, 2, 1) / math.sqrt(dh)
        a = np.exp(a - a.max(-1, keepdims=True))
        a /= a.sum(-1, keepdims=True)
        o = (a @ v).transpose(1, 0, 2).reshape(n, d)
        x = layer_norm(
            x + lin(o, "attention.output.dense"),
            w[p + "attention.output.LayerNorm.weight"],
            w[p + "attention.output.LayerNorm.bias"],
        )
        h = lin(x, "intermediate.dense")
        h = 0.5 * h * (1.0 + erf(h / math.sqrt(2.0)))
        x = layer_norm(
            x + lin(h, "output.dense"),
            w[p + "output.LayerNorm.weight"],
            w[p + "output.LayerNorm.bias"],
        )
    m = x.mean(0)
    return ids, m / np.linalg.norm(m)


def main():
    weights, vocab = load(sys.argv[1])
    for text in sys.argv[2:]:
        ids, e = embed(weights, vocab, text)
        print(json.dumps({"text": text, "tokens": len(ids), "embedding": [float(v) for v in e]}))


if __name__ == "__main__":
    main()
