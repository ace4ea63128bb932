"""The anchors of `scripts/bench-anchors`.

    python3 scripts/bench_anchors.py query [--json FILE] DIR [DIR...]
    python3 scripts/bench_anchors.py sqlite [--seconds S] --dir DIR

query: faiss-cpu on the vectors and queries `cogctl bench query` wrote, one
query at a time. Each DIR holds base.f32, queries.f32 and cograph.json. For
each it times faiss IndexFlatIP on one thread (the exact answer, and the
ground truth for recall) and IndexHNSWFlat(32) at the smallest efSearch of
16, 32, 64, 128, 256 that reaches recall@10 >= 0.95, then prints two markdown
tables: cograph's exact queries beside Flat, and its ANN index (in-process,
and the service's default answer over REST) beside HNSW, each with its
recall against Flat and the ratios.

sqlite: plain SQLite (Python's sqlite3) in DIR, on the service's own schema
(migrations/sqlite/*.sql) with WAL and synchronous=FULL, writing what the service
writes for a 50-node coded delta (the delta row; the touched nodes' open
versions closed; 50 node rows with a 3-byte code; a few edge rows), one
transaction per delta and then 16 per transaction, for S seconds each.
"""

import argparse
import json
import os
import pathlib
import sqlite3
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
    pad = lambda rs: np.array([list(r) + [-1] * (k - len(r)) for r in rs])
    ours = pad(report["results"])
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
        "cograph_recall": recall(ours, truth),
        "ann_used": report["ann_used"],
        "ann_wait_s": report["ann_wait_seconds"],
        "default_p50_ms": report["default_p50_ms"],
        "default_p99_ms": report["default_p99_ms"],
        "default_recall": recall(pad(report["default_results"]), truth),
        "ann_p50_ms": report["engine_ann_p50_ms"],
        "ann_p99_ms": report["engine_ann_p99_ms"],
        "ann_recall": recall(pad(report["engine_ann_results"]), truth),
        "ann_build_s": report["engine_ann_build_seconds"],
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
        "server_rss_peak_bytes": report.get("server_rss_peak_bytes"),
    }


def table(rows):
    out = [
        "| nodes | cograph p50 / p99 (REST) | in-process p50 / p99 | recall@10 | faiss Flat p50 / p99 "
        "| cograph / Flat p50 (REST, in-process) | faiss HNSW32 p50 / p99 (efSearch, recall) "
        "| server RSS per node, settled (peak) |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        rss = r["server_rss_bytes"]
        peak = r.get("server_rss_peak_bytes")
        per_node = f"{rss / r['nodes']:,.0f} B" if rss else "n/a"
        if rss and peak:
            per_node += f" ({peak / r['nodes']:,.0f} B)"
        out.append(
            f"| {r['nodes']:,} | {r['cograph_p50_ms']:.2f} / {r['cograph_p99_ms']:.2f} ms "
            f"| {r['engine_p50_ms']:.2f} / {r['engine_p99_ms']:.2f} ms "
            f"| {r['cograph_recall']:.3f} | {r['flat_p50_ms']:.2f} / {r['flat_p99_ms']:.2f} ms "
            f"| {r['cograph_p50_ms'] / r['flat_p50_ms']:.2f}x, {r['engine_p50_ms'] / r['flat_p50_ms']:.2f}x "
            f"| {r['hnsw_p50_ms']:.3f} / {r['hnsw_p99_ms']:.3f} ms ({r['hnsw_ef']}, {r['hnsw_recall']:.3f}) "
            f"| {per_node} |"
        )
    out += [
        "",
        "| nodes | cograph ANN in-process p50 / p99 | recall@10 | build | faiss HNSW32 p50 / p99 "
        "| recall@10 | build | ANN / HNSW p50 | service default over REST p50 / p99 (ANN used, recall) |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        used = "yes" if r["ann_used"] else "no: exact"
        out.append(
            f"| {r['nodes']:,} | {r['ann_p50_ms']:.3f} / {r['ann_p99_ms']:.3f} ms | {r['ann_recall']:.3f} "
            f"| {r['ann_build_s']:.1f} s | {r['hnsw_p50_ms']:.3f} / {r['hnsw_p99_ms']:.3f} ms "
            f"| {r['hnsw_recall']:.3f} (efSearch {r['hnsw_ef']}) | {r['hnsw_build_s']:.1f} s "
            f"| {r['ann_p50_ms'] / r['hnsw_p50_ms']:.2f}x "
            f"| {r['default_p50_ms']:.2f} / {r['default_p99_ms']:.2f} ms ({used}, {r['default_recall']:.3f}) |"
        )
    return "\n".join(out)


ROBOTS = 64
NODES = 50
EDGES = 10


def sqlite_rate(path, per_tx, seconds):
    """Deltas per second that plain SQLite stores, `per_tx` a transaction."""
    for suffix in ("", "-wal", "-shm"):
        if os.path.exists(path + suffix):
            os.remove(path + suffix)
    db = sqlite3.connect(path, isolation_level=None)
    db.execute("PRAGMA journal_mode=WAL")
    db.execute("PRAGMA synchronous=FULL")
    root = pathlib.Path(__file__).resolve().parent.parent
    for m in sorted((root / "migrations" / "sqlite").glob("*.sql")):
        db.executescript(m.read_text())
    for r in range(ROBOTS):
        db.execute("INSERT INTO robots (name, created_at) VALUES (?, ?)", (f"robot_{r}", "2026-01-01T00:00:00.000Z"))
    seq = [0] * ROBOTS
    done = 0
    end = time.perf_counter() + seconds
    started = time.perf_counter()
    while time.perf_counter() < end:
        db.execute("BEGIN")
        for _ in range(per_tx):
            r = done % ROBOTS
            seq[r] += 1
            v = seq[r]
            robot = f"robot_{r}"
            at = time.strftime("%Y-%m-%dT%H:%M:%S.000Z", time.gmtime())
            db.execute(
                "INSERT INTO deltas (robot, seq, content_hash, codec, heading, explored, bytes, receipt, received_at) "
                "VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?)",
                (robot, v, os.urandom(32), "minilm-k3", None, None, 900, '{"robot":"%s","version":%d}' % (robot, v), at),
            )
            # Re-observations after the first pass: the same ids again.
            ids = [((v - 1) * NODES + i) % (NODES * 20) for i in range(NODES)]
            marks = ",".join("?" * NODES)
            db.execute(
                f"UPDATE node_versions SET to_version = ? WHERE robot = ? AND to_version IS NULL AND node IN ({marks})",
                [v, robot, *ids],
            )
            db.executemany(
                "INSERT INTO node_versions (robot, node, from_version, x, y, z, sx, sy, sz, label, code, feature) "
                "VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?)",
                [(robot, i, v, 1.0, 2.0, 0.5, 0.4, 0.4, 0.4, "chair", b"\x01\x02\x03", b"") for i in ids],
            )
            db.executemany(
                "INSERT OR IGNORE INTO edge_versions (robot, a, b, from_version) VALUES (?, ?, ?, ?)",
                [(robot, ids[i], ids[i + 1], v) for i in range(EDGES)],
            )
            done += 1
        db.execute("COMMIT")
    rate = done / (time.perf_counter() - started)
    db.close()
    return rate


def sqlite_table(seconds, d, service=None):
    path = str(pathlib.Path(d) / "plain-sqlite.db")
    one = sqlite_rate(path, 1, seconds)
    sixteen = sqlite_rate(path, 16, seconds)
    for suffix in ("", "-wal", "-shm"):
        if os.path.exists(path + suffix):
            os.remove(path + suffix)
    lines = [
        "| plain SQLite, the service's schema, WAL, synchronous=FULL | deltas/s |",
        "|---|---|",
        f"| one transaction per delta | {one:.0f} |",
        f"| 16 deltas per transaction | {sixteen:.0f} |",
    ]
    if service is not None:
        lines += [
            "",
            f"the service's {service:.1f} deltas/s is {service / one:.2f}x plain SQLite's "
            f"one-transaction rate and {service / sixteen:.2f}x its 16-per-transaction rate",
        ]
    return "\n".join(lines)


def main():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = p.add_subparsers(dest="part", required=True)
    q = sub.add_parser("query", help="faiss Flat and HNSW beside `cogctl bench query`")
    q.add_argument("dirs", nargs="+", type=pathlib.Path)
    q.add_argument("--json", type=pathlib.Path)
    s = sub.add_parser("sqlite", help="plain SQLite's delta rate on this disk")
    s.add_argument("--seconds", type=float, default=20)
    s.add_argument("--dir", type=pathlib.Path, required=True)
    s.add_argument("--service-rate", type=float, help="the service's deltas/s, for the ratio")
    a = p.parse_args()
    if a.part == "sqlite":
        print(sqlite_table(a.seconds, a.dir, a.service_rate))
        return
    faiss.omp_set_num_threads(1)
    rows = [bench(d) for d in a.dirs]
    print(table(rows))
    if a.json:
        a.json.write_text(json.dumps(rows, indent=2))


if __name__ == "__main__":
    main()
