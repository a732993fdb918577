"""Two sets of training runs compared at equal iterations, paired by seed: the selection scores
the runs logged (``--select-every``: the worse of rough and flat success on the run's own 128 +
128 selection courses) at every iteration both have, from ``--from-iteration`` on.

The tool is ``taichi_quad.lab.compare_runs`` (its docstring says more); ``--help`` lists the flags.
"""
import sys

from taichi_quad.lab.compare_runs import main

if __name__ == "__main__":
    sys.exit(main())
