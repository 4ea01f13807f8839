#!/usr/bin/env python3
"""Splits `reloc localize --refine pnp` predictions by what the refinement did.

usage: tools/refine_breakdown.py DATASET_DIR PREDICTIONS.json [BASELINE.json]

For each predictions file: the median translation (m) / rotation (deg) error of all queries,
the share within 0.5 m, 5 deg, how many were refined, the median error of the refined ones,
and how many refined poses are gross (more than 3 m or 10 deg off: the rule's mistakes).
With BASELINE (the unrefined predictions), also how many refined poses are further from the
truth than the baseline's. Standard library only; reads reloc-dataset and reloc-json files.
"""
import json
import math
import statistics
import sys


def matrix(values):
    return [values[0:4], values[4:8], values[8:12]]


def errors(a, b):
    t = math.dist([r[3] for r in a], [r[3] for r in b])
    # trace(Ra^T Rb)
    tr = sum(a[i][j] * b[i][j] for i in range(3) for j in range(3))
    r = math.degrees(math.acos(max(-1.0, min(1.0, (tr - 1.0) / 2.0))))
    return t, r


def read_json(path):
    try:
        with open(path) as f:
            return json.load(f)
    except (OSError, ValueError) as e:
        sys.exit(f"{path}: {e}")


def poses(path):
    try:
        return {p["name"]: p for p in read_json(path)["predictions"]}
    except (KeyError, TypeError) as e:
        sys.exit(f"{path}: not reloc-json predictions (no {e})")


def main():
    if len(sys.argv) < 3:
        sys.exit(__doc__)
    dataset = read_json(f"{sys.argv[1]}/dataset.json")
    try:
        truth = {f["name"]: matrix(f["world_from_cam"]) for f in dataset["frames"]}
    except (KeyError, TypeError) as e:
        sys.exit(f"{sys.argv[1]}/dataset.json: not a reloc dataset (no {e})")
    preds = poses(sys.argv[2])
    base = poses(sys.argv[3]) if len(sys.argv) > 3 else None
    all_e, refined_e, gross, worse = [], [], 0, 0
    for name, p in preds.items():
        if name not in truth:
            sys.exit(f"{sys.argv[2]}: query {name} is not in {sys.argv[1]}/dataset.json")
        e = errors(matrix(p["world_from_cam"]), truth[name])
        all_e.append(e)
        if (p.get("refine") or {}).get("status") == "refined":
            refined_e.append(e)
            gross += e[0] > 3.0 or e[1] > 10.0
            if base is not None:
                worse += e[0] > errors(matrix(base[name]["world_from_cam"]), truth[name])[0]
    med = lambda es, k: statistics.median(x[k] for x in es) if es else float("nan")
    within = sum(t < 0.5 and r < 5.0 for t, r in all_e) / max(len(all_e), 1)
    line = {
        "predictions": sys.argv[2],
        "queries": len(all_e),
        "median_m": round(med(all_e, 0), 3),
        "median_deg": round(med(all_e, 1), 2),
        "within_0.5m_5deg": round(within, 3),
        "refined": len(refined_e),
        "refined_median_m": round(med(refined_e, 0), 3),
        "refined_median_deg": round(med(refined_e, 1), 2),
        "refined_gross": gross,
    }
    if base is not None:
        line["refined_worse_than_baseline"] = worse
    print(json.dumps(line))


if __name__ == "__main__":
    main()
