"""Would averaging a run's last checkpoints steady its deterministic policy? For each seed of a
experiments/time_to_success.py run folder and each ``--at`` time: the uniform average of the weights
of the last ``--last`` checkpoints written by then (the newest one's observation normaliser),
evaluated like that bench's thresholds (500 rough + 500 flat validation courses).

The tool is ``taichi_quad.lab.checkpoint_average`` (its docstring says more); ``--help`` lists the flags.
"""
import sys

from taichi_quad.lab.checkpoint_average import main

if __name__ == "__main__":
    sys.exit(main())
