#!/usr/bin/env bash
# The refinement's measurements of docs/experiments/refinement.md (issue 30): real redkitchen seq-01, map frames
# 0-599 and test frames 700-999, retrieval (GeM on the ImageNet MobileNetV2, top 3) refined by PnP
# with each kind of local feature, against three ground truths: the dataset's own KinectFusion
# poses, the SfM pseudo ground truth of Brachmann et al. (ICCV 2021) and their D-SLAM poses (the
# split's map and test poses both from the same file, `reloc split --poses`).
#
# Usage: tools/refine_benchmark.sh OUT_DIR [FEATURES...]   (default: orb sift xfeat)
# Needs a release build (cargo build --release -p reloc-cli), the MobileNetV2 and XFeat weights
# (RELOC_WEIGHTS, default ../shared/weights; or `reloc weights fetch mobilenet_v2 xfeat`).
set -euo pipefail
out="${1:?usage: $0 OUT_DIR [FEATURES...]}"
shift
[ $# -eq 0 ] && set -- orb sift xfeat
features=("$@")
data="${RELOC_DATA:-$(dirname "$0")/../../shared/data}"
reloc="${RELOC_BIN:-${CARGO_TARGET_DIR:-target}/release/reloc}"
export RELOC_WEIGHTS="${RELOC_WEIGHTS:-$(dirname "$0")/../../shared/weights}"
mkdir -p "$out"
for gt in ${GROUND_TRUTHS:-sfm kinect dslam}; do
  poses=()
  [ "$gt" != kinect ] && poses=(--poses "$data/7scenes/pgt/redkitchen_seq-01_$gt.txt")
  [ -f "$out/$gt/dataset/dataset.json" ] || "$reloc" --seven-scenes kinect split \
    "$data/7scenes/redkitchen" --train 0-599 --test 700-999 "${poses[@]}" --out "$out/$gt/dataset"
  preds=()
  for f in "${features[@]}"; do
    loc="$out/$gt/loc-$f"
    [ -f "$loc/predictions.json" ] || "$reloc" --seven-scenes kinect localize --dataset "$out/$gt/dataset" \
      --retrieval imagenet --refine pnp --refine-features "$f" ${REFINE_EXTRA:-} --out "$loc"
    preds+=(--pred "$f=$loc/predictions.json")
  done
  "$reloc" eval "${preds[@]}" --gt "$out/$gt/dataset" --out "$out/$gt/eval"
done
