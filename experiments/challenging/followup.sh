#!/usr/bin/env bash
# What was run after the hard_8M sweep (docs/challenging.md): checkpoint choice on validation
# courses, the shipped policies, the easy course's policies on the hard one, the figures and
# the contacts' cost.  Run from the repository root: bash experiments/challenging/followup.sh
set -euo pipefail
O=experiments/challenging
# ship the best seed of each row by validation success (mean of rough and flat)
bash experiments/challenging/ship_best.sh hard_8M hard_drs $O/validation_hard_drs.json policies/hard_drs.pt \
    "seeing DRS, challenging, validation"
bash experiments/challenging/ship_best.sh hard_8M hard_blind_drs $O/validation_hard_blind.json policies/hard_blind.pt \
    "blind DRS, challenging, validation"
# the default course's seeing DRS (vision_6M, 3 seeds) on the challenging test courses
python experiments/evaluate_seeds.py experiments/sweeps/vision_6M/*name=exp5_drs,seed=*/checkpoint_*/last.pt \
    --course challenging --episodes 500 --label "seeing DRS trained on the default course" --out $O/easy_drs_on_hard.json
python analysis/anticipation.py policies/hard_drs.pt policies/hard_blind.pt --labels seeing blind --episodes 200 \
    --out figures/anticipation.png --json $O/anticipation.json
python analysis/gait_table.py policies/hard_drs.pt policies/hard_blind.pt policies/drs.pt policies/static.pt \
    --course challenging --episodes 100 --out $O/gait_table.json --md $O/gait_table.md
python bench/contacts_cost.py --rounds 2 | tee bench/results/contacts_cost.md
# the shipped default-course policies under the new contacts (their earlier figures predate them)
for p in drs blind; do
    python experiments/evaluate_seeds.py policies/$p.pt --episodes 500 --label "shipped $p.pt on the default course, new contacts" \
        --out $O/shipped_${p}_default_course_new_contacts.json
done
