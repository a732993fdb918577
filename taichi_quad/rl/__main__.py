"""``python -m taichi_quad.rl``: the trainer (the same as ``python rl/ppo.py``; ``--help`` lists the flags)."""
from .runner import main

if __name__ == "__main__":
    main(description="Train a policy with PPO on taichi_quad (or any Gymnasium vector env id).")
