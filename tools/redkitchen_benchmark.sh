#!/usr/bin/env bash
# The real-data run of docs/experiments/redkitchen.md (issues 6 and 10): 7-Scenes redkitchen seq-01, frames 0-599
# as the map/training part and 700-999 as the test part (the 100-frame gap keeps the test
# trajectory away from the last training poses), the RGB-D depth filled by the built-in densifier
# at 120x90, torchvision's ImageNet MobileNetV2 frozen with the `cpu` preset's correlation head
# and the `cpu-tokens` preset's spatial-token Transformer (indoor values), each real-only and
# Out-of-Distribution, localised with GeM retrieval on the
# ImageNet MobileNetV2 (and the weight-free colour histogram and the oracle NN as diagnostics),
# the prediction read whole and rotation-only, and refined geometrically (PnP with the RGB-D and
# with the fused depth), evaluated.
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
# Two CPU heads on the same frozen backbone: `cpu` (the correlation head on the whole 3x4 map,
# the preset's 8 x 250 steps) and `cpu-tokens` (3x5 spatial tokens into the Transformer, 6 x 25
# steps, as in the issue-10 run before the correlation head existed).
heads=("cpu:--token-grid 3x4" "cpu-tokens:--epochs 6 --steps 25")
for entry in "${heads[@]}"; do
  preset="${entry%%:*}"
  read -r -a extra <<< "${entry#*:}"
  for synth in none out; do
    "$reloc" train --dataset "$out/dataset" --depth "$out/depth" --synth "$synth" --preset "$preset" \
      "${extra[@]}" --scene-preset indoor --feature-cache "$out/feature-cache" \
      --out "$out/train-$preset-$synth"
  done
done
preds=()
for r in imagenet histogram thumbnail oracle; do
  "$reloc" localize --dataset "$out/dataset" --retrieval "$r" --oracle-max-rotation-deg 15 \
    --short-side 90 --out "$out/loc-retrieval-$r"
  preds+=(--pred "retrieval only ($r NN)=$out/loc-retrieval-$r/predictions.json")
done
for entry in "${heads[@]}"; do
  preset="${entry%%:*}"
  for synth in none out; do
    for r in imagenet oracle; do
      for take in both rotation; do
        "$reloc" localize --dataset "$out/dataset" --model "$out/train-$preset-$synth" --retrieval "$r" \
          --oracle-max-rotation-deg 15 --take "$take" --out "$out/loc-$preset-$synth-$r-$take"
        preds+=(--pred "$preset synth $synth ($r NN, $take)=$out/loc-$preset-$synth-$r-$take/predictions.json")
      done
    done
  done
done
# Geometric refinement (issue 15, beyond the paper): the GeM retrieval's answer and the
# Out-of-Distribution cpu-tokens model's, refined by PnP against the top 3 retrieved map images
# with the RGB-D depth of the map frames and with the fused depth of `reloc depth`.
for depth in rgbd fused; do
  depth_flag=()
  [ "$depth" = fused ] && depth_flag=(--refine-depth "$out/depth")
  "$reloc" localize --dataset "$out/dataset" --retrieval imagenet --refine pnp "${depth_flag[@]}" \
    --out "$out/loc-retrieval-imagenet-pnp-$depth"
  preds+=(--pred "retrieval only (imagenet NN) + PnP ($depth depth)=$out/loc-retrieval-imagenet-pnp-$depth/predictions.json")
  "$reloc" localize --dataset "$out/dataset" --model "$out/train-cpu-tokens-out" --retrieval imagenet \
    --refine pnp "${depth_flag[@]}" --out "$out/loc-cpu-tokens-out-imagenet-pnp-$depth"
  preds+=(--pred "cpu-tokens synth out (imagenet NN) + PnP ($depth depth)=$out/loc-cpu-tokens-out-imagenet-pnp-$depth/predictions.json")
done
"$reloc" eval "${preds[@]}" --gt "$out/dataset" --scene redkitchen --out "$out/eval"
