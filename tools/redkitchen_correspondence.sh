#!/usr/bin/env bash
# Issue 35's real-data run of the correspondence head (the `cpu-xfeat` preset): 7-Scenes
# redkitchen seq-01, map frames 0-599 and test frames 700-999 (kinect reading), posed and scored
# by the SfM pseudo ground truth (`7scenes/pgt/redkitchen_seq-01_sfm.txt`, one consistent
# reconstruction), the RGB-D depth densified at 120x90, real-only and Out-of-Distribution models
# (indoor values, the preset's 8 x 250 steps), localised with GeM on the ImageNet MobileNetV2
# and the fused map depth, evaluated against the NN's own pose.
#
# Usage: tools/redkitchen_correspondence.sh OUT_DIR
# Needs a release build (cargo build --release -p reloc-cli) and the weights of RELOC_WEIGHTS
# (default ../shared/weights): mobilenet_v2-b0353104.pth and xfeat.pt.
set -euo pipefail
out="${1:?usage: $0 OUT_DIR}"
data="${RELOC_DATA:-$(dirname "$0")/../../shared/data}"
reloc="${RELOC_BIN:-${CARGO_TARGET_DIR:-target}/release/reloc}"
export RELOC_WEIGHTS="${RELOC_WEIGHTS:-$(dirname "$0")/../../shared/weights}"
mkdir -p "$out"
t0=$(date +%s)
"$reloc" --seven-scenes kinect split --dataset "$data/7scenes/redkitchen" --train 0-599 --test 700-999 \
  --poses "$data/7scenes/pgt/redkitchen_seq-01_sfm.txt" --out "$out/dataset"
"$reloc" depth --dataset "$out/dataset" --sparse dataset --dense densify --short-side 90 --out "$out/depth"
for synth in none out; do
  "$reloc" train --dataset "$out/dataset" --depth "$out/depth" --synth "$synth" --preset cpu-xfeat \
    --scene indoor --feature-cache "$out/feature-cache" --out "$out/train-$synth"
done
"$reloc" localize --dataset "$out/dataset" --retrieval imagenet --short-side 90 --out "$out/loc-nn"
preds=(--pred "retrieval only (imagenet NN)=$out/loc-nn/predictions.json")
for synth in none out; do
  "$reloc" localize --dataset "$out/dataset" --model "$out/train-$synth" --depth "$out/depth" \
    --retrieval imagenet --out "$out/loc-$synth"
  preds+=(--pred "cpu-xfeat synth $synth (imagenet NN)=$out/loc-$synth/predictions.json")
done
"$reloc" eval "${preds[@]}" --gt "$out/dataset" --scene redkitchen --out "$out/eval"
echo "wall $(( $(date +%s) - t0 )) s"
