"""The Python side of `reloc bench localize`: the same map, the same queries decoded into
memory first, one warm-up pass, then one `Localizer.localize` call per query timed one by one.

    python tools/bench_python_localize.py DATASET [--retrieval histogram] [--short-side 90]
        [--refine-features orb] [--queries N]

Prints the same JSON line as `reloc bench localize --json` (BENCHMARKS.md, "Python").
"""

import argparse
import json
import statistics
import time

import reloc


def main() -> None:
    p = argparse.ArgumentParser()
    p.add_argument("dataset")
    p.add_argument("--retrieval", default="histogram")
    p.add_argument("--short-side", type=int, default=90)
    p.add_argument("--refine-features")
    p.add_argument("--queries", type=int, default=0)
    a = p.parse_args()
    ds = reloc.open_dataset(a.dataset)
    t0 = time.perf_counter()
    loc = reloc.Localizer(
        ds,
        retrieval=a.retrieval,
        short_side=a.short_side,
        refine="pnp" if a.refine_features else None,
        features=a.refine_features,
    )
    map_secs = time.perf_counter() - t0
    idx = ds.indices("test")
    if a.queries > 0:
        idx = idx[: a.queries]
    queries = [(ds.image(i), ds.intrinsics[i], ds.names[i]) for i in idx]
    for img, k, name in queries:
        loc.localize(img, k, name=name)
    ms = []
    for img, k, name in queries:
        t = time.perf_counter()
        loc.localize(img, k, name=name)
        ms.append((time.perf_counter() - t) * 1e3)
    print(
        json.dumps(
            {
                "queries": len(ms),
                "map_load_secs": map_secs,
                "median_ms_per_query": statistics.median(ms),
                "mean_ms_per_query": sum(ms) / len(ms),
                "retrieval": a.retrieval,
                "refine_features": a.refine_features,
            }
        )
    )


if __name__ == "__main__":
    main()
