#!/usr/bin/env bash
# After hard_8M_rows: choose the baseline seed on validation courses, ship it as
# policies/hard_baseline.pt, and test whether it uses its LiDAR.  From the repository root.
set -euo pipefail
O=experiments/challenging
bash experiments/challenging/ship_best.sh hard_8M_rows hard_baseline $O/validation_hard_baseline.json \
    policies/hard_baseline.pt "baseline, challenging, validation"
python experiments/challenging/blinded.py policies/hard_baseline.pt policies/hard_drs.pt --out $O/blinded.json
