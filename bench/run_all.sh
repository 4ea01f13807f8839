#!/usr/bin/env bash
# Every side-by-side benchmark of BENCHMARKS.md in one run, reloc against PyTorch on this CPU
# (2 threads each). Prints one JSON line per comparison:
#   {"what": ..., "reloc_ms": ..., "pytorch_ms": ..., "ratio": reloc_ms / pytorch_ms}
# (the localisation line adds both sides' images/s), then the forward-warping comparisons.
#
#   bench/run_all.sh [ITERS]      (default 5 timed iterations, the median reported)
#
# Builds the release examples it needs and, where bench/pytorch/.venv is missing, creates it
# from bench/pytorch/requirements.txt (PyPI; about 1.5 min and 5 GB). Run on a quiet machine:
# a build or a second benchmark at the same time distorts both sides. RELOC_DATA: the shared
# data for the warping benchmark (default ../shared/data; skipped where missing).
set -euo pipefail
cd "$(dirname "$0")/.."
ITERS="${1:-5}"
T="${CARGO_TARGET_DIR:-target}/release/examples"
VENV=bench/pytorch/.venv
PY="$VENV/bin/python"

cargo build --release -q -p reloc-model --example bench_compare -p reloc-synth --example bench_warp
if [ ! -x "$PY" ]; then
  echo "setting up $VENV (PyPI) ..." >&2
  python3 -m venv "$VENV"
  "$VENV/bin/pip" install -q --upgrade pip
  "$VENV/bin/pip" install -q -r bench/pytorch/requirements.txt
fi

echo "# $(date -u +%FT%TZ) $(nproc) cores, $(grep -m1 'model name' /proc/cpuinfo | cut -d: -f2 | xargs); load: $(cut -d' ' -f1-3 /proc/loadavg)" >&2
RELOC_OUT=$(mktemp)
TORCH_OUT=$(mktemp)
trap 'rm -f "$RELOC_OUT" "$TORCH_OUT"' EXIT
# RAYON_NUM_THREADS=2 and torch.set_num_threads(2): the same two threads on each side.
RAYON_NUM_THREADS=2 "$T/bench_compare" "$ITERS" > "$RELOC_OUT"
(cd bench/pytorch && "../../$PY" bench_compare.py --threads 2 --iters "$ITERS") > "$TORCH_OUT"
"$PY" - "$RELOC_OUT" "$TORCH_OUT" <<'EOF'
import json, sys
reloc = {r["what"]: r for r in map(json.loads, open(sys.argv[1]))}
torch = {r["what"]: r for r in map(json.loads, open(sys.argv[2]))}
for what, r in reloc.items():
    t = torch.get(what)
    if t is None:
        continue
    line = {"what": what, "reloc_ms": r["reloc_ms"], "pytorch_ms": t["pytorch_ms"],
            "ratio": round(r["reloc_ms"] / t["pytorch_ms"], 3)}
    if "images_per_s" in r:
        line["reloc_images_per_s"] = r["images_per_s"]
        line["pytorch_images_per_s"] = t["images_per_s"]
    print(json.dumps(line))
EOF

export RELOC_DATA="${RELOC_DATA:-$(cd .. && pwd)/shared/data}"
if [ -d "$RELOC_DATA" ]; then
  "$T/bench_warp" "" 1000000 full 1 | tail -1
  (cd bench/pytorch && "../../$PY" warp_bench.py --threads 2) | tail -1
  for n in 1 10; do
    "$T/bench_warp" "" 1000000 320x180 "$n" | tail -1
    (cd bench/pytorch && "../../$PY" warp_bench.py --threads 2 --size 320x180 --sources "$n") | tail -1
  done
else
  echo "# RELOC_DATA=$RELOC_DATA missing: forward-warping comparison skipped" >&2
fi
echo "# load after: $(cut -d' ' -f1-3 /proc/loadavg)" >&2
