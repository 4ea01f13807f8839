#!/usr/bin/env bash
# The side-by-side benchmarks of BENCHMARKS.md in one run: the paper model (burn flex vs
# PyTorch) at 16 and 8 pairs, then forward warping (reloc vs PyTorch) at 640x480 with one source
# and at 320x180 with 1 and 10 sources. Run on a quiet machine from the repository root, after
#   cargo build --release -p reloc-model --example bench_model -p reloc-synth --example bench_warp
# and the venv of bench/pytorch/README.md. RELOC_DATA: the shared data (default ../shared/data).
set -euo pipefail
cd "$(dirname "$0")/.."
T="${CARGO_TARGET_DIR:-target}/release/examples"
export RELOC_DATA="${RELOC_DATA:-$(cd ../shared/data && pwd)}"
PY=bench/pytorch/.venv/bin/python
uptime
for pairs in 16 8; do
  "$T/bench_model" 3 "$pairs" | tail -1
  (cd bench/pytorch && ../../$PY bench_model.py --threads 2 --iters 3 --batch "$pairs")
done
"$T/bench_warp" "" 1000000 full 1 | tail -1
(cd bench/pytorch && ../../$PY warp_bench.py --threads 2)
for n in 1 10; do
  "$T/bench_warp" "" 1000000 320x180 "$n" | tail -1
  (cd bench/pytorch && ../../$PY warp_bench.py --threads 2 --size 320x180 --sources "$n")
done
uptime
