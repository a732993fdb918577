"""Would choosing a run's checkpoint on courses of its own steady the policy a user gets?

The tool is ``taichi_quad.lab.checkpoint_selection`` (its docstring says more); ``--help`` lists the flags.
"""
import sys

from taichi_quad.lab.checkpoint_selection import main

if __name__ == "__main__":
    sys.exit(main())
