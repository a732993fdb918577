"""Time to a good policy: wall clock from the start of the default training command to a
checkpoint that crosses the validation courses, per training seed.

The tool is ``taichi_quad.lab.time_to_success`` (its docstring says more); ``--help`` lists the flags.
"""
import sys

from taichi_quad.lab.time_to_success import main

if __name__ == "__main__":
    sys.exit(main())
