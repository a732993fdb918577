"""Torch's thread count around the parts of a run that want their own (docs/training.md).

The rollout's and the evaluations' forward passes are small and alternate with Taichi kernels;
on two threads, torch's OpenMP workers (libgomp) spin after each pass and compete with Taichi's
workers for the cores, so they run on one (docs/throughput.md, "Torch threads").  The update's
matmuls use two.
"""
import contextlib
import os

import torch


def default_threads() -> int:
    """Torch threads where a config says 0: min(2, CPUs)."""
    return max(1, min(2, os.cpu_count() or 1))


@contextlib.contextmanager
def torch_threads(n: int):
    """Run the block with ``n`` torch (OpenMP / MKL) threads (0: :func:`default_threads`), then
    restore the previous count."""
    n = n or default_threads()
    old = torch.get_num_threads()
    if n != old:
        torch.set_num_threads(n)
    try:
        yield
    finally:
        if n != old:
            torch.set_num_threads(old)
