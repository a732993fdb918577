"""Taichi initialisation for entry points (scripts, tests).  Library code never calls ti.init."""
from __future__ import annotations

import taichi as ti

_ARCHS = {"cpu": "cpu", "gpu": "gpu", "cuda": "cuda", "vulkan": "vulkan", "metal": "metal"}


def init(arch: str = "cpu", fp64: bool = False, threads: int | None = None, debug: bool = False,
         seed: int = 0, **kwargs) -> None:
    """Initialise Taichi for taichi_quad.

    arch: "cpu" or "gpu" (or a specific GPU backend name).  fp64: use float64 everywhere.
    ``advanced_optimization=False`` cuts the compile time of the large physics kernel
    several-fold with no measured runtime loss; ``fast_math=False`` keeps NaN checks honest;
    ``make_cpu_multithreading_loop=False``: Taichi 1.7's CPU pass that blocks range-fors per
    thread gives each thread at least 512 iterations, so up to ~1000 envs ran on one core
    (measured: 512 envs, CPU time / wall time 1.00 with it, 1.87 without).
    ``offline_cache_max_size_of_files`` = 1 GiB: the package's kernels (forward, and the
    differentiable path's stages and their adjoints) fill about 90 MB of Taichi's on-disk kernel
    cache, close to its 100 MB default, past which it evicts a quarter of it (LRU) and the next
    run compiles those kernels again.
    """
    if arch not in _ARCHS:
        raise ValueError(f"arch: expected one of {sorted(_ARCHS)}, got {arch!r}")
    opts = dict(
        arch=getattr(ti, _ARCHS[arch]),
        default_fp=ti.f64 if fp64 else ti.f32,
        advanced_optimization=False,
        fast_math=False,
        make_cpu_multithreading_loop=False,
        random_seed=seed,
        debug=debug,
        log_level=ti.WARN,
        offline_cache_max_size_of_files=1 << 30,
    )
    if threads is not None:
        opts["cpu_max_num_threads"] = int(threads)
    opts.update(kwargs)
    ti.init(**opts)
