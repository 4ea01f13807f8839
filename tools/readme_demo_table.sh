#!/usr/bin/env bash
# Puts a demo run's summary table (DIR/results/summary.md, written by `reloc demo` and `reloc
# run`) into README.md between the demo-table markers, with the run's date. Usage, after the
# default demo:  tools/readme_demo_table.sh reloc-out/demo
set -euo pipefail
cd "$(dirname "$0")/.."
dir="${1:?usage: tools/readme_demo_table.sh DEMO_OUTPUT_DIR}"
summary="$dir/results/summary.md"
test -s "$summary" || { echo "no $summary: run \`reloc demo --out $dir\` first" >&2; exit 1; }
date="$(date -u -r "$summary" +%Y-%m-%d)"
python3 - "$summary" "$date" <<'PY'
import sys
summary, date = open(sys.argv[1]).read().strip(), sys.argv[2]
readme = open("README.md").read()
start, end = "<!-- demo-table:start -->", "<!-- demo-table:end -->"
i, j = readme.index(start) + len(start), readme.index(end)
block = f"\n{summary}\n\n(`reloc demo`, release build, 2-core AMD EPYC, {date}.)\n"
open("README.md", "w").write(readme[:i] + block + readme[j:])
PY
echo "README.md: demo table from $summary ($date)"
