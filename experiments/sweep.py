"""Table 1 as a Ray Tune sweep: named experiments x training seeds, each trial trained,
checkpointed and evaluated on 500 + 500 test courses; mean and 95 % t intervals over seeds.

    python experiments/sweep.py                                   # Table 1 rows x seeds 0 1 2, local Ray
    python experiments/sweep.py exp5_drs blind_drs --seeds 0 1 2 3 4
    python experiments/sweep.py --address auto --storage /shared/sweeps   # on a running cluster
    python experiments/sweep.py --list                            # the experiments it knows

Re-running the same command resumes the sweep (finished trials are not rerun). Trials and
``summary.{md,json}`` go to ``experiments/sweeps/<--name>/``. Needs ``pip install -e '.[sweep]'``.
See taichi_quad/sweep.py and docs/experiments.md.
"""
import sys

from taichi_quad.sweep import main

if __name__ == "__main__":
    sys.exit(main())
