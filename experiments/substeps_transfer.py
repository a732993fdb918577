"""Does a policy trained at one physics substep still work at another? One policy evaluated on
the same validation courses with ``ModelConfig.substeps`` set to each value in turn.

The tool is ``taichi_quad.lab.substeps_transfer`` (its docstring says more); ``--help`` lists the flags.
"""
import sys

from taichi_quad.lab.substeps_transfer import main

if __name__ == "__main__":
    sys.exit(main())
