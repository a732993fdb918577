"""Paired continuations: resume a set of training runs from one of their checkpoints with other
flags, so that a late-training change is compared with the runs' own continuation from the same
weights, optimiser state and courses.

The tool is ``taichi_quad.lab.continue_runs`` (its docstring says more); ``--help`` lists the flags.
"""
import sys

from taichi_quad.lab.continue_runs import main

if __name__ == "__main__":
    sys.exit(main())
