#!/usr/bin/env bash
# Issue 35's ablations on the built-in street (the default demo's world), in the layout of the
# paper's Table 3 (training data x head) and Table 4 (a share of the real training images, each
# with one Out-of-Distribution synthetic view, against all real images), with the paper's
# numbers beside. Every model is localised against the whole map with the same NN: the demo's
# GeM (ImageNet MobileNetV2) retrieval, passed as an hloc pairs file, so that the rows differ
# only in what was trained.
#
#   Table 3: real only / In-Distribution / Out-of-Distribution, each with
#     - the paper's MLP and Transformer heads on frozen ImageNet MobileNetV2 embeddings
#       (`--preset cpu --head mlp|transformer`),
#     - the CPU correlation head (`--preset cpu`),
#     - the correspondence head on frozen XFeat (`--preset cpu-xfeat`: the demo's own models).
#   Table 4 (cpu-xfeat): 10%, 25%, 50% of the 1,600 map images (every 10th, 4th, 2nd) with
#     their synthetic views, against all real images (the demo's real-only model) and all images
#     with theirs (the demo's Out-of-Distribution model); and all images with the pool redrawn
#     every epoch (4 x 1,600 synthetic views). The number of synthetic views is the curve's axis.
#
# Usage: tools/street_ablation.sh DEMO_OUT OUT_DIR
#   DEMO_OUT: a finished `reloc demo --out DEMO_OUT` with the cpu-xfeat models (xfeat.pt found).
# Needs a release build (cargo build --release -p reloc-cli) and RELOC_WEIGHTS (default
# ../shared/weights) with mobilenet_v2-b0353104.pth and xfeat.pt. Each step is skipped when its
# output exists (the run resumes). Writes OUT_DIR/ablation.md.
set -euo pipefail
demo="${1:?usage: $0 DEMO_OUT OUT_DIR}"
out="${2:?usage: $0 DEMO_OUT OUT_DIR}"
# shellcheck source=tools/lib/demo_models.sh
source "$(dirname "$0")/lib/demo_models.sh"
t0=$(date +%s)
# Table 3.
for synth in none in out; do
  for head in mlp transformer; do
    train "t3-$head-$synth" "$data" --preset cpu --head "$head" --synth "$synth"
    locate "t3-$head-$synth" "$out/t3-$head-$synth"
  done
  train "t3-correlation-$synth" "$data" --preset cpu --synth "$synth"
  locate "t3-correlation-$synth" "$out/t3-correlation-$synth"
done
for pair in none:train-real in:train-in out:train-ood; do
  locate "t3-correspondence-${pair%%:*}" "$demo/${pair#*:}" --depth "$depth"
done

# Table 4: every Nth map image (frames 0-1599 are the map, 1600-2199 the test split).
for share in 10:10 25:4 50:2; do
  pct="${share%%:*}" every="${share#*:}"
  sub="$out/data-$pct"
  if [ ! -f "$sub/dataset.json" ]; then
    train_list=$(seq -s, 0 "$every" 1599)
    "$reloc" split --dataset "$data" --train "$train_list" --test 1600-2199 --out "$sub"
  fi
  train "t4-$pct-out" "$sub" --preset cpu-xfeat --synth out "${xfeat[@]}"
  locate "t4-$pct-out" "$out/t4-$pct-out" --depth "$depth"
done
REFRESH=1 train "t4-100-out-refresh1" "$data" --preset cpu-xfeat --synth out "${xfeat[@]}"
locate "t4-100-out-refresh1" "$out/t4-100-out-refresh1" --depth "$depth"

# Scores: median m / deg of every row, and the GeM NN's.
preds=(--pred "GeM NN=$gem")
for f in "$out"/loc/*/predictions.json; do
  name="$(basename "$(dirname "$f")")"
  preds+=(--pred "$name=$f")
done
"$reloc" eval "${preds[@]}" --gt "$data" --scene street --out "$out/eval"

python3 - "$out/eval/results.json" "$out/ablation.md" "$(( $(date +%s) - t0 ))" <<'EOF'
import json, sys
doc = json.load(open(sys.argv[1]))
rows = {r["method"]: r["cells"][0] for r in doc["table"]["rows"]}
def cell(name):
    s = rows.get(name)
    if s is None:
        return "-"
    return f"{s['median_translation_m']:.2f} / {s['median_rotation_deg']:.1f}"
nn = rows["GeM NN"]
nn_t, nn_r = nn["median_translation_m"], nn["median_rotation_deg"]
def ratio(name):
    s = rows.get(name)
    if s is None:
        return "-"
    return f"{s['median_translation_m'] / nn_t:.2f}x / {s['median_rotation_deg'] / nn_r:.2f}x"
synth_label = {"none": "real only", "in": "In-Distribution", "out": "Out-of-Distribution"}
paper3 = {"in": ("6.0 / 18.6", "5.8 / 16.2"), "none": ("-", "-"), "out": ("-", "3.85 / 7.18 (Table 1)")}
md = [
    "# Ablations on the built-in street (issue 35)",
    "",
    f"Median translation (m) / rotation (deg) of the 600 test queries of the default demo's world, every model localised from the demo's GeM NN ({nn_t:.2f} m / {nn_r:.1f} deg) against the whole map; the demo's schedule (4 x 400 steps of 16 pairs); the correspondence head localised with its preset's 128 Gauss-Newton steps (`eval_iterations`; 8 in training). Made by `tools/street_ablation.sh` in {int(sys.argv[3])} s.",
    "",
    "## Table 3: training data x head",
    "",
    "| training | MLP | Transformer | correlation (`cpu`) | correspondence (`cpu-xfeat`) | paper Street, MLP | paper Street, Transformer |",
    "|---|---|---|---|---|---|---|",
]
for synth in ["none", "in", "out"]:
    md.append(
        f"| {synth_label[synth]} | {cell(f't3-mlp-{synth}')} | {cell(f't3-transformer-{synth}')} | "
        f"{cell(f't3-correlation-{synth}')} | {cell(f't3-correspondence-{synth}')} | "
        f"{paper3[synth][0]} | {paper3[synth][1]} |"
    )
md += [
    "",
    "The paper's heads (MLP, Transformer) here read frozen ImageNet MobileNetV2 embeddings, not a ResNet-34 fine-tuned for 1,200 epochs; the paper reports Street for In-Distribution in Table 3 and Out-of-Distribution in Table 1.",
    "",
    "Against the NN (translation x / rotation x):",
    "",
    "| training | MLP | Transformer | correlation | correspondence |",
    "|---|---|---|---|---|",
]
for synth in ["none", "in", "out"]:
    md.append(
        f"| {synth_label[synth]} | {ratio(f't3-mlp-{synth}')} | {ratio(f't3-transformer-{synth}')} | "
        f"{ratio(f't3-correlation-{synth}')} | {ratio(f't3-correspondence-{synth}')} |"
    )
md += [
    "",
    "## Table 4: a share of the real images, each with one Out-of-Distribution view (`cpu-xfeat`)",
    "",
    "| real images | synthetic views | median m / deg | against the NN |",
    "|---|---|---|---|",
    f"| 1,600 (all real, no synthetic) | 0 | {cell('t3-correspondence-none')} | {ratio('t3-correspondence-none')} |",
]
for pct, n in [(10, 160), (25, 400), (50, 800)]:
    md.append(f"| {n} ({pct}%) | {n} | {cell(f't4-{pct}-out')} | {ratio(f't4-{pct}-out')} |")
md.append(f"| 1,600 (100%) | 1,600 | {cell('t3-correspondence-out')} | {ratio('t3-correspondence-out')} |")
md.append(f"| 1,600, pool redrawn every epoch | 6,400 | {cell('t4-100-out-refresh1')} | {ratio('t4-100-out-refresh1')} |")
md += [
    "",
    "The paper (7-Scenes, Table 4): Chess all real 0.13 m / 5.25 deg, 10% + synthetic 0.11 / 4.32, 25% 0.08 / 2.88, 50% 0.06 / 2.15, Out-of-Distribution 0.03 / 1.10; Heads 0.17 / 13.7, 0.15 / 12.4, 0.14 / 11.3, 0.13 / 9.81, 0.04 / 2.78.",
    "",
]
open(sys.argv[2], "w").write("\n".join(md))
print("\n".join(md))
EOF
