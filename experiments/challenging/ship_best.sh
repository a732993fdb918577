#!/usr/bin/env bash
# Evaluate one row's seeds on validation courses and ship the best one (by the mean of rough and
# flat success) as an exported policy.  Never the test courses.
#   bash experiments/challenging/ship_best.sh SWEEP ROW VALIDATION_JSON OUT_PT LABEL
set -euo pipefail
[ $# -eq 5 ] || { echo "usage: $0 SWEEP ROW VALIDATION_JSON OUT_PT LABEL" >&2; exit 2; }
S=experiments/sweeps/$1
VAL=1049576  # 2**20 + 1000: validation courses, never the test set (2**20)
python experiments/evaluate_seeds.py $S/*name=$2,seed=*/checkpoint_*/last.pt --episodes 200 --seed-base $VAL \
    --label "$5" --out "$3"
best=$(python -c "
import json, sys; d = json.load(open(sys.argv[1]))
print(max(d['checkpoints'], key=lambda r: r['rough_success_rate'] + r['flat_success_rate'])['checkpoint'])" "$3")
echo "$3: best $best"
python rl/export_policy.py "$best" "$4"
