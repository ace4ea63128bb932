#!/usr/bin/env python3
"""How the middle tiers were chosen: held-out top-5 (every row coded) of
plain PCA, vocabulary-weighted PCA (what `cogctl codec train --kind
transform` fits) and faiss product quantization, at the same bytes.

Needs numpy and faiss-cpu (the venv `scripts/bench-anchors` makes):
    target/bench-venv/bin/python scripts/tier_probe.py
The shipped tiers are measured by `cogctl codec eval`, not by this probe.
"""
import json, zlib, warnings
from pathlib import Path
import numpy as np

DATA = Path(__file__).resolve().parent.parent / "data" / "embeddings"
E = np.fromfile(DATA / "embeddings.f32", dtype="<f4").reshape(-1, 384).astype(np.float64)
rows = [l.rstrip("\n").split("\t") for l in open(DATA / "rows.tsv")][1:]
classes = json.load(open(DATA / "vocab.json"))["classes"]
index = {c["name"]: i for i, c in enumerate(classes)}
cls = np.array([index[r[1]] for r in rows])
desc = np.array([r[2] == "description" for r in rows])
held = np.array([zlib.crc32(r[3].encode()) % 4 == 0 for r in rows])
indoor = np.array([classes[c]["domain"] == "indoor" for c in cls])
names = E[[c["first_row"] for c in classes]]
unit = lambda x: x / np.linalg.norm(x, axis=1, keepdims=True)
train = unit(E[~(desc & held)])
splits = {"indoor": desc & held & indoor, "other": desc & held & ~indoor}

def top5(decoded, m):
    s = decoded @ names.T
    t = s[np.arange(len(s)), cls[m]]
    return ((s > t[:, None]).sum(1) < 5).mean()

def transform(weighted, clip=2.0):
    mu = train.mean(0)
    if weighted:
        w, q = np.linalg.eigh(names.T @ names / len(names) + 1e-3 * np.eye(384))
        L, Li = q @ np.diag(np.sqrt(w)) @ q.T, q @ np.diag(1 / np.sqrt(w)) @ q.T
    else:
        L = Li = np.eye(384)
    z = (train - mu) @ L
    w, u = np.linalg.eigh(np.cov(z.T))
    u, sig = u[:, ::-1], np.sqrt(np.maximum(w[::-1], 1e-12))

    def code(x, nbytes):
        lo, hi = -64.0, 64.0
        for _ in range(80):
            mid = (lo + hi) / 2
            b = np.clip(np.round(np.log2(sig) - mid), 0, 8)
            lo, hi = (mid, hi) if b.sum() > 8 * nbytes else (lo, mid)
        b = np.clip(np.round(np.log2(sig) - hi), 0, 8).astype(int)
        y, out = ((unit(x) - mu) @ L) @ u, np.zeros((len(x), 384))
        for i in np.nonzero(b)[0]:
            n, step = 2 ** b[i], 2 * clip * sig[i] / 2 ** b[i]
            out[:, i] = (np.clip(np.floor(y[:, i] / step), -n // 2, n // 2 - 1) + 0.5) * step
        return unit(out @ u.T @ Li + mu)
    return code

def pq(nbytes):
    import faiss
    q = faiss.ProductQuantizer(384, nbytes, 8)
    with warnings.catch_warnings():
        q.train(train.astype("f4"))
    return lambda x: unit(q.decode(q.compute_codes(unit(x).astype("f4"))).astype(np.float64))

print("| method | bytes | indoor top-5 | other top-5 |\n|---|---|---|---|")
print("| raw | 388 | %.3f | %.3f |" % tuple(top5(unit(E[m]), m) for m in splits.values()))
for nbytes in (16, 32):
    for name, make in (("PCA", lambda: transform(False)), ("weighted PCA", lambda: transform(True))):
        f = make()
        print("| %s | %d | %.3f | %.3f |" % ((name, nbytes) + tuple(top5(f(E[m], nbytes), m) for m in splits.values())))
    f = pq(nbytes)
    print("| faiss PQ%dx8 | %d | %.3f | %.3f |" % ((nbytes, nbytes) + tuple(top5(f(E[m]), m) for m in splits.values())))
