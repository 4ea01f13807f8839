#!/usr/bin/env bash
# Issue 35's learning curves on the built-in street (the default demo's world): the median
# error of the demo's real-only and Out-of-Distribution `cpu-xfeat` models against
#   - training steps: the demo's schedule (epochs of 400 steps of 16 pairs, seed 0, a constant
#     learning rate, one pool of 1,600 synthetic views) run for EPOCHS epochs each (default
#     "1 4 16": 400, 1,600 = the demo's own models, 6,400 steps);
#   - the number of synthetic views: the Out-of-Distribution model at the demo's 1,600 steps
#     with its pool of 1,600 views redrawn every 4 (the demo), 2 and 1 epochs: 1,600, 3,200 and
#     6,400 distinct views; real only (no synthetic view) is the reference line.
# Every model is localised from the demo's GeM NN against the whole map, with the fused depth,
# so that the points differ only in what was trained. Log axes, so that the compute a target
# needs can be read off.
#
# Usage: tools/learning_curve.sh DEMO_OUT OUT_DIR
#   DEMO_OUT: a finished `reloc demo --out DEMO_OUT` with the cpu-xfeat models (xfeat.pt found).
# Needs a release build (cargo build --release -p reloc-cli), RELOC_WEIGHTS (default
# ../shared/weights) and the plotting example `learning_curve` (reloc-pipeline's; built by the
# README's `cargo test --workspace`, or here by its `--no-run`; PLOT_BIN to name it). Resumes. Writes OUT_DIR/curve.md,
# steps.tsv, views.tsv and the figures steps_m.png, steps_deg.png, views_m.png, views_deg.png.
set -euo pipefail
demo="${1:?usage: $0 DEMO_OUT OUT_DIR}"
out="${2:?usage: $0 DEMO_OUT OUT_DIR}"
# shellcheck source=tools/lib/demo_models.sh
source "$(dirname "$0")/lib/demo_models.sh"
plot="${PLOT_BIN:-${CARGO_TARGET_DIR:-target}/debug/examples/learning_curve}"
[ -x "$plot" ] || cargo test --workspace --no-run  # the test build: its features, nothing rebuilt
t0=$(date +%s)
read -r -a epochs <<<"${EPOCHS:-1 4 16}"
# The demo trains cpu-xfeat on two CPU replicas (its commands.txt): the same here.
devices=(--devices cpu,cpu)
# The preset's learning rate drops x0.1 every 6 epochs, which the demo's 4 never reach: the
# longer runs keep it constant too (the preset's file with the step moved past every run), so
# that the points differ in steps only.
preset="$out/cpu-xfeat-constant-lr.toml"
sed 's/^lr_step_epochs = .*/lr_step_epochs = 100000/' "$(dirname "$0")/../configs/cpu-xfeat.toml" >"$preset"
grep -q '^lr_step_epochs = 100000$' "$preset" || { echo "$preset: no lr_step_epochs to change" >&2; exit 1; }

# Against training steps.
for e in "${epochs[@]}"; do
  for synth in none out; do
    name="steps-$synth-$e"
    if [ "$e" = 4 ]; then
      model="$demo/train-$([ "$synth" = none ] && echo real || echo ood)"
    else
      schedule=(--epochs "$e" --steps 400 --seed 0)
      # One pool of 1,600 views for the whole run (the views' axis is below).
      REFRESH=$e train "$name" "$data" --preset "$preset" --synth "$synth" "${devices[@]}" "${xfeat[@]}"
      model="$out/$name"
    fi
    locate "$name" "$model" --depth "$depth"
  done
done
# Against the number of synthetic views (the demo's 4 epochs; REFRESH 4 is the demo's model).
schedule=(--epochs 4 --steps 400 --seed 0)
for r in 2 1; do
  REFRESH=$r train "views-refresh$r" "$data" --preset cpu-xfeat --synth out "${devices[@]}" "${xfeat[@]}"
  locate "views-refresh$r" "$out/views-refresh$r" --depth "$depth"
done

preds=(--pred "GeM NN=$gem")
for f in "$out"/loc/*/predictions.json; do
  preds+=(--pred "$(basename "$(dirname "$f")")=$f")
done
"$reloc" eval "${preds[@]}" --gt "$data" --scene street --out "$out/eval"

python3 - "$out" "${epochs[*]}" "$(( $(date +%s) - t0 ))" <<'PY'
import json, sys
out, epochs, secs = sys.argv[1], [int(e) for e in sys.argv[2].split()], int(sys.argv[3])
doc = json.load(open(f"{out}/eval/results.json"))
rows = {r["method"]: r["cells"][0] for r in doc["table"]["rows"]}
def med(name):
    s = rows[name]
    return s["median_translation_m"], s["median_rotation_deg"]
nn = med("GeM NN")
label = {"none": "real only", "out": "Out-of-Distribution"}
steps = ["series\tx\tmedian_m\tmedian_deg", f"GeM NN\t-\t{nn[0]}\t{nn[1]}"]
md = ["# Learning curves on the built-in street (issue 35)", "",
      f"Median error of the 600 test queries from the demo's GeM NN ({nn[0]:.2f} m / {nn[1]:.2f} deg), `cpu-xfeat`, seed 0, fused depth, 128 solver steps at inference. Made by `tools/learning_curve.sh` in {secs} s.", "",
      "| training steps (batch 16) | real only m / deg | Out-of-Distribution m / deg |", "|---|---|---|"]
for e in epochs:
    cells = []
    for synth in ["none", "out"]:
        m, d = med(f"steps-{synth}-{e}")
        steps.append(f"{label[synth]}\t{400 * e}\t{m}\t{d}")
        cells.append(f"{m:.2f} / {d:.2f}")
    md.append(f"| {400 * e:,} | {cells[0]} | {cells[1]} |")
real4 = med("steps-none-4")
views = ["series\tx\tmedian_m\tmedian_deg", f"GeM NN\t-\t{nn[0]}\t{nn[1]}", f"real only\t-\t{real4[0]}\t{real4[1]}"]
md += ["", "| synthetic views (1,600 steps) | Out-of-Distribution m / deg |", "|---|---|",
       f"| 0 (real only) | {real4[0]:.2f} / {real4[1]:.2f} |"]
for n, name in [(1600, "steps-out-4"), (3200, "views-refresh2"), (6400, "views-refresh1")]:
    m, d = med(name)
    views.append(f"Out-of-Distribution\t{n}\t{m}\t{d}")
    md.append(f"| {n:,} | {m:.2f} / {d:.2f} |")
md += ["", "Figures: `steps_m.png`, `steps_deg.png`, `views_m.png`, `views_deg.png`.", ""]
open(f"{out}/steps.tsv", "w").write("\n".join(steps) + "\n")
open(f"{out}/views.tsv", "w").write("\n".join(views) + "\n")
open(f"{out}/curve.md", "w").write("\n".join(md))
print("\n".join(md))
PY
"$plot" "$out/steps.tsv" "$out/steps" "training steps"
"$plot" "$out/views.tsv" "$out/views" "synthetic views"
