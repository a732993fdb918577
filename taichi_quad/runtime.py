"""Taichi initialisation for entry points (scripts, tests).  Library code never calls ti.init."""
from __future__ import annotations

import functools

import taichi as ti

_ARCHS = {"cpu": "cpu", "gpu": "gpu", "cuda": "cuda", "vulkan": "vulkan", "metal": "metal"}


def init(arch: str = "cpu", fp64: bool = False, threads: int | None = None, debug: bool = False,
         seed: int = 0, frontend_memo: bool = True, **kwargs) -> None:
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
    ``frontend_memo`` (default on): memoise two pure steps of Taichi's Python frontend that it
    redoes at every node and every ``ti.func`` call site (see ``memoise_frontend``); the kernels
    and the error messages are the same, a kernel's first launch is faster.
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
    memoise_frontend(frontend_memo)
    ti.init(**opts)


def shutdown() -> None:
    """End Taichi's runtime now (``ti.reset()``): frees its fields and writes the kernels this
    process compiled to Taichi's on-disk kernel cache.  Taichi writes that cache only when its
    program is finalised, at ``ti.reset`` / ``ti.init`` or at a normal interpreter exit; a process
    that is killed instead (a Ray Tune trial's worker is) loses them, and the next process
    compiles the same kernels cold again.  Fields and envs of this runtime are unusable after."""
    ti.reset()


_ORIGINAL = {}


def memoise_frontend(on: bool = True) -> bool:
    """Memoise two pure steps of Taichi 1.7's Python frontend (on=False restores Taichi's own).

    Taichi turns a kernel's Python AST into its IR in Python, and for the physics step kernel that
    is a third of a cold compile and nearly all of a compile served from its on-disk kernel cache
    (which keys on the IR, so the frontend runs every time). Two of its steps are pure functions
    that it recomputes at every visit, and a ``ti.func`` is re-visited at each of its inlined call
    sites and each pass of a ``ti.static`` loop:

    * ``ASTTransformerContext.get_pos_info(node)``, the "File ..., line N" text with a caret line
      (built with ``textwrap``) that every AST node gets as debug info: 83 k calls for 6.3 k
      distinct texts when the step kernel compiles. Memoised on what the text depends on: the
      file, the function, its first line and indent, the node's type and extent, and the text
      of the node's first line.
    * ``inspect.getsourcelines`` / ``getsourcefile`` of each ``ti.func``, re-read and re-tokenised
      at each of its ~960 call sites. Memoised per function object.

    The AST itself is still parsed afresh for every call site (Taichi's builders write into it).
    Returns whether the memo is on. Does nothing (returns False) if this Taichi lacks the hooks.
    """
    try:
        from taichi.lang import kernel_impl
        from taichi.lang.ast import ast_transformer_utils as atu
        ctx_cls = atu.ASTTransformerContext
        if not _ORIGINAL:
            _ORIGINAL.update(pos=ctx_cls.get_pos_info, lines=kernel_impl.getsourcelines,
                             file=kernel_impl.getsourcefile)
    except (ImportError, AttributeError):
        return False
    if not on:
        ctx_cls.get_pos_info = _ORIGINAL["pos"]
        kernel_impl.getsourcelines, kernel_impl.getsourcefile = _ORIGINAL["lines"], _ORIGINAL["file"]
        return False
    pos_original = _ORIGINAL["pos"]
    texts = {}
    block_nodes = ("For", "While", "FunctionDef", "If")  # their text stops at the body's first line

    def get_pos_info(self, node):
        kind = type(node).__name__
        try:
            key = (self.file, self.lineno_offset, self.func.func.__name__, self.indent, kind, node.lineno,
                   node.col_offset, node.end_lineno, node.end_col_offset,
                   node.body[0].lineno if kind in block_nodes else None,
                   self.src[node.lineno - 1])  # the node's own line: a reloaded, edited file gets new texts
        except (AttributeError, IndexError, TypeError):  # a node without a full position: Taichi's own
            return pos_original(self, node)
        text = texts.get(key)
        if text is None:
            text = texts[key] = pos_original(self, node)
        return text

    get_pos_info.memo = texts
    ctx_cls.get_pos_info = get_pos_info
    lines_memo = functools.lru_cache(maxsize=None)(_ORIGINAL["lines"])
    file_memo = functools.lru_cache(maxsize=None)(_ORIGINAL["file"])

    def getsourcelines(obj):
        src, start = lines_memo(obj)
        return list(src), start  # a fresh list: the caller must not edit the memo's

    kernel_impl.getsourcelines, kernel_impl.getsourcefile = getsourcelines, file_memo
    return True
