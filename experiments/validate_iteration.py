"""Sets of training runs compared at one iteration on the validation courses, paired by seed:
each run's ``iter_<K>.pt`` on 500 rough + 500 flat validation courses (seed base 2**20 + 1000,
never the test courses), deterministic policy, the worse terrain's success per seed, and each
set's difference from the first, paired by seed (mean +- 95 % t).

The tool is ``taichi_quad.lab.validate_iteration`` (its docstring says more); ``--help`` lists the flags.
"""
import sys

from taichi_quad.lab.validate_iteration import main

if __name__ == "__main__":
    sys.exit(main())
