"""usearch's HNSW on a kNN data set, the peer reference of `koala bench knn`.

Usage: python usearch_knn_reference.py ROWS.npy QUERIES.npy K THREADS EF[,EF...]

Builds one index per dtype (f32 and i8; cosine metric, connectivity 16, expansion_add 128) on
THREADS threads, then for each expansion_search EF searches every query alone on one thread and
times each call. Prints one JSON object: the usearch version and, per dtype and EF, the build
seconds, the median and p95 latency in µs, the µs per query of one batched call and the keys found (for recall, computed by koala
against its exact search). A peer reference only: koala never needs it.
"""
import json
import sys
import time

import numpy as np
import usearch
from usearch.index import Index


def main():
    rows_path, queries_path, k, threads, efs = sys.argv[1:6]
    k, threads = int(k), int(threads)
    efs = [int(e) for e in efs.split(",")]
    rows = np.load(rows_path, mmap_mode="r")
    queries = np.ascontiguousarray(np.load(queries_path), dtype=np.float32)
    runs = []
    for dtype in ("f32", "i8"):
        index = Index(ndim=rows.shape[1], metric="cos", dtype=dtype, connectivity=16, expansion_add=128)
        t = time.perf_counter()
        step = 1 << 18
        for start in range(0, rows.shape[0], step):
            part = np.ascontiguousarray(rows[start:start + step], dtype=np.float32)
            index.add(np.arange(start, start + part.shape[0], dtype=np.uint64), part, threads=threads)
        build_s = time.perf_counter() - t
        for ef in efs:
            index.expansion_search = ef
            index.search(queries[0], k, threads=1)
            lat, keys = [], []
            for q in queries:
                t = time.perf_counter_ns()
                m = index.search(q, k, threads=1)
                lat.append((time.perf_counter_ns() - t) / 1e3)
                keys.append([int(v) for v in m.keys])
            lat.sort()
            t = time.perf_counter()
            index.search(queries, k, threads=1)
            batch_us = (time.perf_counter() - t) * 1e6 / max(1, len(queries))
            runs.append({
                "index": f"usearch-hnsw-{dtype}",
                "ef": ef,
                "build_s": build_s,
                "median_us": lat[len(lat) // 2] if lat else 0.0,
                "p95_us": lat[min(len(lat) - 1, max(0, int(np.ceil(0.95 * len(lat))) - 1))] if lat else 0.0,
                "batch_us": batch_us,
                "keys": keys,
            })
        del index
    json.dump({"version": usearch.__version__, "runs": runs}, sys.stdout)


if __name__ == "__main__":
    main()
