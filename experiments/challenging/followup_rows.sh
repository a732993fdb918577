#!/usr/bin/env bash
# What was run after the hard_8M_rows and hard_8M_smooth sweeps (docs/challenging.md): the
# generated tables, and the gait of each row's seed 0 (the smoothness variants trained seed 0
# only, so hard_drs's seed 0 is their control).  From the repository root:
#   bash experiments/challenging/followup_rows.sh rows      # after hard_8M_rows
#   bash experiments/challenging/followup_rows.sh smooth    # after hard_8M_smooth
set -euo pipefail
S=experiments/sweeps
O=experiments/challenging
ck() { ls $S/$1/*name=$2,seed=$3_*/checkpoint_*/last.pt | tail -1; }
gait() { python analysis/gait_table.py "$@" --course challenging --episodes 60; }
case "${1:-}" in
rows)
    gait "$(ck hard_8M hard_drs 0)" "$(ck hard_8M_rows hard_static_vx4 0)" "$(ck hard_8M_rows hard_static_vxvy4 0)" \
        "$(ck hard_8M_rows hard_baseline 0)" --labels hard_drs hard_static_vx4 hard_static_vxvy4 hard_baseline \
        --out $O/gait_table_rows.json --md $O/gait_table_rows.md ;;
smooth)
    gait "$(ck hard_8M hard_drs 0)" "$(ck hard_8M_smooth hard_drs_acc5 0)" "$(ck hard_8M_smooth hard_drs_substep 0)" \
        --labels hard_drs hard_drs_acc5 hard_drs_substep --out $O/gait_table_smooth.json --md $O/gait_table_smooth.md ;;
*) echo "usage: $0 rows|smooth" >&2; exit 2 ;;
esac
python experiments/readme_tables.py
