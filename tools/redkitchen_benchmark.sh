#!/usr/bin/env bash
# The real-data run of BENCHMARKS.md (issues 6 and 10): 7-Scenes redkitchen seq-01, frames 0-599
# as the map/training part and 700-999 as the test part (the 100-frame gap keeps the test
# trajectory away from the last training poses), the RGB-D depth filled by the built-in densifier
# at 120x90, the `cpu` preset (torchvision's ImageNet MobileNetV2, frozen, the correlation head on
# its whole 3x4 feature map; 8 epochs x 250 steps, indoor values) real-only and
# Out-of-Distribution, localised with GeM retrieval on the
# ImageNet MobileNetV2 (and the weight-free colour histogram and the oracle NN as diagnostics),
# the prediction read whole and rotation-only, evaluated.
#
# Usage: tools/redkitchen_benchmark.sh OUT_DIR [file|kinect]   (default kinect)
# Needs a release build (cargo build --release -p reloc-cli) and the MobileNetV2 weights
# (RELOC_WEIGHTS, default ../shared/weights; or `reloc weights fetch mobilenet_v2`).
set -euo pipefail
out="${1:?usage: $0 OUT_DIR [file|kinect]}"
cal="${2:-kinect}"
data="${RELOC_DATA:-$(dirname "$0")/../../shared/data}"
reloc="${RELOC_BIN:-${CARGO_TARGET_DIR:-target}/release/reloc}"
export RELOC_WEIGHTS="${RELOC_WEIGHTS:-$(dirname "$0")/../../shared/weights}"
mkdir -p "$out"
"$reloc" --seven-scenes "$cal" split "$data/7scenes/redkitchen" --train 0-599 --test 700-999 --out "$out/dataset"
"$reloc" depth --dataset "$out/dataset" --sparse dataset --dense densify --short-side 90 --out "$out/depth"
for synth in none out; do
  "$reloc" train --dataset "$out/dataset" --depth "$out/depth" --synth "$synth" --preset cpu \
    --token-grid 3x4 --scene-preset indoor --out "$out/train-$synth"
done
preds=()
for r in imagenet histogram thumbnail oracle; do
  "$reloc" localize --dataset "$out/dataset" --retrieval "$r" --oracle-max-rotation-deg 15 \
    --short-side 90 --out "$out/loc-retrieval-$r"
  preds+=(--pred "retrieval only ($r NN)=$out/loc-retrieval-$r/predictions.json")
done
for synth in none out; do
  for r in imagenet oracle; do
    for take in both rotation; do
      "$reloc" localize --dataset "$out/dataset" --model "$out/train-$synth" --retrieval "$r" \
        --oracle-max-rotation-deg 15 --take "$take" --out "$out/loc-$synth-$r-$take"
      preds+=(--pred "synth $synth ($r NN, $take)=$out/loc-$synth-$r-$take/predictions.json")
    done
  done
done
"$reloc" eval "${preds[@]}" --gt "$out/dataset" --scene redkitchen --out "$out/eval"
