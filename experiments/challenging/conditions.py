"""Policies on the same validation courses under changed conditions at evaluation only: the
LiDAR zeroed (what a blind robot's network is fed), a longer time limit, or both.

The tool is ``taichi_quad.lab.conditions`` (its docstring says more); ``--help`` lists the flags.
"""
import sys

from taichi_quad.lab.conditions import main

if __name__ == "__main__":
    sys.exit(main())
