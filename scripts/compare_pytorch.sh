#!/usr/bin/env bash
# opde against the same network in PyTorch (../shared/anchors/pytorch_same_net.py), interleaved
# in one sitting, one thread each (issue 15; docs/performance.md has the results). Needs the
# reference's virtual environment:
#   python3 -m venv ~/venv-torch && ~/venv-torch/bin/pip install torch numpy
# Usage: scripts/compare_pytorch.sh [ROUNDS] [OUT.jsonl]; prints min / median per measure.
set -euo pipefail
cd "$(dirname "$0")/.."
rounds="${1:-5}"
out="${2:-target/compare-pytorch.jsonl}"
py="${OPDE_TORCH_PYTHON:-$HOME/venv-torch/bin/python}"
anchor="../shared/anchors/pytorch_same_net.py"
cargo build --release --locked -q -p opde
opde=target/release/opde
: > "$out"
# config mode reps warmup
measures=("cpu infer 20 3" "cpu train 20 3" "paper infer 5 1" "paper train 3 1")
for r in $(seq "$rounds"); do
  echo "round $r of $rounds" >&2
  for m in "${measures[@]}"; do
    read -r config mode reps warmup <<< "$m"
    "$opde" bench --config "$config" --mode "$mode" --reps "$reps" --warmup "$warmup" --threads 1 --json >> "$out"
    "$py" "$anchor" "$mode" --config "$config" --threads 1 --reps "$reps" --warmup "$warmup" >> "$out"
  done
done
python3 - "$out" <<'PY'
import json, sys, collections
times = collections.defaultdict(list)
for line in open(sys.argv[1]):
    d = json.loads(line)
    for row in d["rows"]:
        times[(d["config"], d["mode"], d["impl"])].append(row["total"])
print("| config | mode | opde min / median ms | PyTorch min / median ms | speed ratio (PyTorch min / opde min) |")
print("|---|---|---|---|---|")
for config in ["cpu", "paper"]:
    for mode in ["infer", "train"]:
        o = sorted(times[(config, mode, "opde")]); t = sorted(times[(config, mode, "torch")])
        if not o or not t:
            continue
        med = lambda v: v[len(v) // 2]
        print(f"| {config} | {mode} | {o[0]:.1f} / {med(o):.1f} | {t[0]:.1f} / {med(t):.1f} | {t[0] / o[0]:.2f} |")
PY
