# Shared by the tools that retrain the default demo's models on its world (street_ablation.sh,
# learning_curve.sh); sourced, not run. Before sourcing, set `demo` (a finished `reloc demo
# --out DEMO_OUT` with the cpu-xfeat models) and `out` (the tool's output folder). Sets
# `reloc`, `data`, `depth`, `gem` (the demo's GeM predictions), `pairs` (its NN of every test
# query as hloc pairs), `xfeat` (the --backbone-weights flag) and the functions `train` and
# `locate`, which skip a step whose output exists (so the tools resume).
reloc="${RELOC_BIN:-${CARGO_TARGET_DIR:-target}/release/reloc}"
export RELOC_WEIGHTS="${RELOC_WEIGHTS:-$(dirname "${BASH_SOURCE[0]}")/../../../shared/weights}"
data="$demo/world/dataset"
depth="$demo/depth"
gem="$demo/results/predictions_retrieval_only__GeM_ImageNet_MobileNetV2_320x180_.json"
for f in "$data/dataset.json" "$depth" "$gem" "$demo/train-ood/checkpoint.safetensors"; do
  [ -e "$f" ] || { echo "$f is missing: run reloc demo --out $demo first" >&2; exit 1; }
done
grep -q '"train_preset": "cpu-xfeat"' "$demo/plan.json" \
  || { echo "$demo was not trained with cpu-xfeat (xfeat.pt not found when it ran)" >&2; exit 1; }
[ -x "$reloc" ] || { echo "$reloc not found: cargo build --release -p reloc-cli (or set RELOC_BIN)" >&2; exit 1; }
mkdir -p "$out"
xfeat=(--backbone-weights "$RELOC_WEIGHTS/xfeat.pt")
# The demo's schedule; a tool may change it before calling `train`.
schedule=(--epochs 4 --steps 400 --seed 0)

# The demo's GeM NN of every test query, as hloc pairs.
pairs="$out/gem-pairs.txt"
if [ ! -s "$pairs" ]; then
  python3 - "$gem" "$pairs" <<'PY'
import json, sys
preds = json.load(open(sys.argv[1]))["predictions"]
with open(sys.argv[2], "w") as f:
    for p in preds:
        f.write(f"{p['name']} {p['nn']}\n")
PY
fi

# [REFRESH=N] train NAME DATASET [reloc train flags...]: trains into $out/NAME unless done, the
# pool of synthetic views redrawn every REFRESH epochs (default 4, the demo's: one pool).
train() {
  local name="$1" dataset="$2"
  shift 2
  if [ ! -f "$out/$name/checkpoint.safetensors" ]; then
    "$reloc" train --dataset "$dataset" --depth "$depth" "${schedule[@]}" --pool-refresh "${REFRESH:-4}" \
      --feature-cache "$out/feature-cache" --resume --out "$out/$name" "$@"
  fi
}
# locate NAME MODEL_DIR [flags...]: localises the demo's test split with MODEL_DIR from the GeM NN.
locate() {
  local name="$1" model="$2"
  shift 2
  if [ ! -f "$out/loc/$name/predictions.json" ]; then
    "$reloc" localize --dataset "$data" --model "$model" --pairs "$pairs" --out "$out/loc/$name" "$@"
  fi
}
