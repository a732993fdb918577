#!/usr/bin/env bash
# What was run after the hard_8M sweep (docs/challenging.md): checkpoint choice on validation
# courses, the shipped policies, the easy course's policies on the hard one, the figures and
# the contacts' cost.  Run from the repository root: bash experiments/challenging/followup.sh
set -euo pipefail
S=experiments/sweeps/hard_8M
O=experiments/challenging
VAL=1049576  # 2**20 + 1000: validation courses, never the test set (2**20)
python experiments/evaluate_seeds.py $S/*name=hard_drs,seed=*/checkpoint_*/last.pt --episodes 200 --seed-base $VAL \
    --label "seeing DRS, challenging, validation" --out $O/validation_hard_drs.json
python experiments/evaluate_seeds.py $S/*name=hard_blind_drs,seed=*/checkpoint_*/last.pt --episodes 200 --seed-base $VAL \
    --label "blind DRS, challenging, validation" --out $O/validation_hard_blind.json
# ship the best seed of each by validation success (mean of rough and flat)
for pair in "validation_hard_drs.json policies/hard_drs.pt" "validation_hard_blind.json policies/hard_blind.pt"; do
    set -- $pair
    best=$(python -c "
import json,sys; d=json.load(open('$O/$1'))
b=max(d['checkpoints'], key=lambda r: r['rough_success_rate'] + r['flat_success_rate']); print(b['checkpoint'])")
    echo "$1: best $best"
    python rl/export_policy.py "$best" "$2"
done
# the default course's seeing DRS (vision_6M, 3 seeds) on the challenging test courses
python experiments/evaluate_seeds.py experiments/sweeps/vision_6M/*name=exp5_drs,seed=*/checkpoint_*/last.pt \
    --course challenging --episodes 500 --label "seeing DRS trained on the default course" --out $O/easy_drs_on_hard.json
python analysis/anticipation.py policies/hard_drs.pt policies/hard_blind.pt --labels seeing blind --episodes 200 \
    --out figures/anticipation.png --json $O/anticipation.json
python analysis/gait_table.py policies/hard_drs.pt policies/hard_blind.pt policies/drs.pt policies/static.pt \
    --course challenging --episodes 100 --out $O/gait_table.json | tee $O/gait_table.md
python bench/contacts_cost.py --rounds 2 | tee bench/results/contacts_cost.md
# the shipped default-course policies under the new contacts (their earlier figures predate them)
for p in drs blind; do
    python experiments/evaluate_seeds.py policies/$p.pt --episodes 500 --label "shipped $p.pt on the default course, new contacts" \
        --out $O/shipped_${p}_default_course_new_contacts.json
done
