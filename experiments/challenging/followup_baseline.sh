#!/usr/bin/env bash
# After hard_8M_rows: choose the baseline seed on validation courses, ship it as
# policies/hard_baseline.pt, and test whether it uses its LiDAR.  From the repository root.
set -euo pipefail
S=experiments/sweeps/hard_8M_rows
O=experiments/challenging
VAL=1049576  # 2**20 + 1000: validation courses, never the test set (2**20)
python experiments/evaluate_seeds.py $S/*name=hard_baseline,seed=*/checkpoint_*/last.pt --episodes 200 --seed-base $VAL \
    --label "baseline, challenging, validation" --out $O/validation_hard_baseline.json
best=$(python -c "
import json; d=json.load(open('$O/validation_hard_baseline.json'))
b=max(d['checkpoints'], key=lambda r: r['rough_success_rate'] + r['flat_success_rate']); print(b['checkpoint'])")
echo "best $best"
python rl/export_policy.py "$best" policies/hard_baseline.pt
python experiments/challenging/blinded.py policies/hard_baseline.pt policies/hard_drs.pt --out $O/blinded.json
