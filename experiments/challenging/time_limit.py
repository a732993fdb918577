"""The shipped challenging-course policies under a longer time limit, at evaluation only
(trained with 30 s = 750 steps): how many of the time-outs are slow crossings
(``conditions.py`` with steps=750 and steps=1125, i.e. 30 s and 45 s).

    python experiments/challenging/time_limit.py     # writes experiments/challenging/time_limit.json

200 rough + 200 flat validation courses (seed base 2**20 + 1000) per policy and limit.
"""
import sys

from taichi_quad.lab.conditions import main

if __name__ == "__main__":
    main(["policies/hard_drs.pt", "policies/hard_blind.pt", "--condition", "steps=750", "--condition", "steps=1125",
          "--out", "experiments/challenging/time_limit.json", *sys.argv[1:]])
