"""Evaluate a checkpoint or exported policy on fresh courses: 100 rough + 100 flat episodes
(both with obstacles), deterministic policy, on seeds training never uses.

    python rl/evaluate.py runs/<name>/checkpoints/last.pt [--episodes 100] [--out eval.json]
    python rl/evaluate.py policies/drs.pt --seed-base 1049576     # validation courses, not the test set

Prints and writes JSON: success rate, fall rate, mean speed, mean progress per terrain, and
where the failures happened.  The code is ``taichi_quad.rl.evaluate``.
"""
from taichi_quad.rl.evaluate import main

if __name__ == "__main__":
    main(description=__doc__)
