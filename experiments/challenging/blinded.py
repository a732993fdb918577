"""Does a seeing policy use what it sees?  Each policy on the same validation courses twice: as
trained, and with its LiDAR zeroed at evaluation (``conditions.py`` with those two conditions).

    python experiments/challenging/blinded.py policies/hard_baseline.pt policies/hard_drs.pt \\
        --out experiments/challenging/blinded.json

200 rough + 200 flat validation courses (seed base 2**20 + 1000) per policy and condition.
"""
import sys

from taichi_quad.lab.conditions import main

if __name__ == "__main__":
    argv = sys.argv[1:]
    if "--out" not in argv:
        argv += ["--out", "experiments/challenging/blinded.json"]
    main(argv + ["--condition", "as trained", "--condition", "blinded"])
