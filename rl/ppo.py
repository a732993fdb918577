"""Train a policy with PPO on taichi_quad (or any Gymnasium vector env id).

    python rl/ppo.py --envs 512                       # the 'parallel' preset on TaichiQuad-v0
    python rl/ppo.py --preset paper --envs 512        # the paper's RLlib hyperparameters
    python rl/ppo.py --env-id Pendulum-v1 --envs 16   # any gymnasium.make_vec id
    python rl/ppo.py --resume runs/<name>/checkpoints/last.pt

Every field of PPOConfig is a flag (``--total-steps``, ``--lr``, ...); ``--help`` lists them.
A run folder ``runs/<name>/`` gets ``config.json``, ``metrics.jsonl`` (one line per
iteration), TensorBoard events and ``checkpoints/`` (every ``--checkpoint-every`` iterations,
at the end and on Ctrl-C).  The trainer is the package ``taichi_quad.rl``; docs/training.md
describes the presets and the options.
"""
from taichi_quad.rl.runner import main

if __name__ == "__main__":
    main(description=__doc__)
