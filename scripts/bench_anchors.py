"""The anchors of `scripts/bench-anchors`: faiss-cpu on the vectors and queries
`cogctl bench query` wrote, in the same run, one query at a time.

    python3 scripts/bench_anchors.py DIR [DIR...]

Each DIR holds base.f32, queries.f32 and cograph.json. For each it times
faiss IndexFlatIP on one thread (the exact answer, and the ground truth for
recall) and IndexHNSWFlat(32) at the smallest efSearch of 16, 32, 64, 128,
256 that reaches recall@10 >= 0.95, then prints one markdown table with
cograph's latency, its recall against Flat, and the ratios. With --json FILE
the rows are written there too.
"""

import argparse
import json
import pathlib
import time

import faiss
import numpy as np


def load(d):
    report = json.loads((d / "cograph.json").read_text())
    dim = report["dim"]
    base = np.fromfile(d / "base.f32", dtype="<f4").reshape(-1, dim)
    queries = np.fromfile(d / "queries.f32", dtype="<f4").reshape(-1, dim)
    assert len(base) == report["nodes"], (len(base), report["nodes"])
    return report, base, queries


def timed(index, queries, k):
    """Per-query latency (ms) and ids, one query per search call."""
    ms, ids = [], []
    for _ in range(10):
        index.search(queries[:1], k)
    for q in queries:
        t = time.perf_counter()
        _, i = index.search(q[None, :], k)
        ms.append((time.perf_counter() - t) * 1e3)
        ids.append(i[0])
    return np.array(ms), np.array(ids)


def recall(got, truth):
    k = truth.shape[1]
    return float(np.mean([len(set(g[:k]) & set(t)) / k for g, t in zip(got, truth)]))


def pct(ms, q):
    return float(np.percentile(ms, q))


def bench(d):
    report, base, queries = load(d)
    k = report["k"]
    flat = faiss.IndexFlatIP(base.shape[1])
    flat.add(base)
    flat_ms, truth = timed(flat, queries, k)
    ours = [list(r) + [-1] * (k - len(r)) for r in report["results"]]
    t = time.perf_counter()
    hnsw = faiss.IndexHNSWFlat(base.shape[1], 32, faiss.METRIC_INNER_PRODUCT)
    hnsw.add(base)
    build_s = time.perf_counter() - t
    for ef in (16, 32, 64, 128, 256):
        hnsw.hnsw.efSearch = ef
        hnsw_ms, hnsw_ids = timed(hnsw, queries, k)
        hnsw_recall = recall(hnsw_ids, truth)
        if hnsw_recall >= 0.95:
            break
    return {
        "nodes": report["nodes"],
        "cograph_p50_ms": report["p50_ms"],
        "cograph_p99_ms": report["p99_ms"],
        "cograph_recall": recall(np.array(ours), truth),
        "engine_p50_ms": report["engine_p50_ms"],
        "engine_p99_ms": report["engine_p99_ms"],
        "flat_p50_ms": pct(flat_ms, 50),
        "flat_p99_ms": pct(flat_ms, 99),
        "hnsw_p50_ms": pct(hnsw_ms, 50),
        "hnsw_p99_ms": pct(hnsw_ms, 99),
        "hnsw_recall": hnsw_recall,
        "hnsw_ef": ef,
        "hnsw_build_s": build_s,
        "fill_nodes_per_second": report["fill_nodes_per_second"],
        "server_rss_bytes": report.get("server_rss_bytes"),
    }


def table(rows):
    out = [
        "| nodes | cograph p50 / p99 (REST) | in-process p50 / p99 | recall@10 | faiss Flat p50 / p99 "
        "| cograph / Flat p50 (REST, in-process) | faiss HNSW32 p50 / p99 (efSearch, recall) "
        "| server RSS per node |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        rss = r["server_rss_bytes"]
        per_node = f"{rss / r['nodes'] / 1024:.1f} KB" if rss else "n/a"
        out.append(
            f"| {r['nodes']:,} | {r['cograph_p50_ms']:.2f} / {r['cograph_p99_ms']:.2f} ms "
            f"| {r['engine_p50_ms']:.2f} / {r['engine_p99_ms']:.2f} ms "
            f"| {r['cograph_recall']:.3f} | {r['flat_p50_ms']:.2f} / {r['flat_p99_ms']:.2f} ms "
            f"| {r['cograph_p50_ms'] / r['flat_p50_ms']:.2f}x, {r['engine_p50_ms'] / r['flat_p50_ms']:.2f}x "
            f"| {r['hnsw_p50_ms']:.3f} / {r['hnsw_p99_ms']:.3f} ms ({r['hnsw_ef']}, {r['hnsw_recall']:.3f}) "
            f"| {per_node} |"
        )
    return "\n".join(out)


def main():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("dirs", nargs="+", type=pathlib.Path)
    p.add_argument("--json", type=pathlib.Path)
    a = p.parse_args()
    faiss.omp_set_num_threads(1)
    rows = [bench(d) for d in a.dirs]
    print(table(rows))
    if a.json:
        a.json.write_text(json.dumps(rows, indent=2))


if __name__ == "__main__":
    main()
