"""Per-env state packed into the columns of one (n_envs, width) Taichi ndarray.

The simulator keeps its per-env state in a few ndarrays passed to its kernels as arguments,
not in fields: a kernel compiled for one env count then serves every other (an ndarray's shape
is a run-time argument, a field's is part of the compiled kernel), and Taichi's offline cache
reuses it across processes (``bench/compile_once.py`` measures both).  Few arrays, because each
ndarray argument of a launch costs about as much as the launch itself (docs/throughput.md).

A :class:`Layout` names consecutive column blocks of such an array: ``count`` entries of
``width`` columns each (``width`` 1: scalars; > 1: vectors).  Inside a kernel,
``Layout.view(arr)`` gives an object whose attributes read and write the blocks with the
syntax of a field::

    S = ti.static([LAYOUT.view(F)])[0]   # in the kernel (ti.static: built once, at compile time)
    S.q[e, i] = S.q[e, i] + 1.0          # scalar block: an element, read or written
    v = S.anchor[e, c]                   # vector block: a ti.Vector (read)
    S.anchor.put(e, c, v)                # vector block: written
    S.body_force[e]                      # a block of one entry: the env index alone

Offsets are compile-time constants; the env index and the entry index may be run-time values.
"""
from typing import Dict, Sequence, Tuple

import numpy as np
import taichi as ti
from taichi.lang import impl


class Layout:
    """Named column blocks ``(name, count, width)`` of a packed per-env array."""

    def __init__(self, blocks: Sequence[Tuple[str, int, int]]):
        self.blocks: Dict[str, Tuple[int, int, int]] = {}
        at = 0
        for name, count, width in blocks:
            if name in self.blocks:
                raise ValueError(f"layout: block {name!r} given twice")
            if count < 1 or width < 1:
                raise ValueError(f"layout: block {name!r} needs count >= 1 and width >= 1, got {count}, {width}")
            self.blocks[name] = (at, int(count), int(width))
            at += count * width
        self.width = at
        self._key = tuple((n,) + b for n, b in self.blocks.items())

    def __hash__(self):
        return hash(self._key)

    def __eq__(self, other):
        return isinstance(other, Layout) and self._key == other._key

    def __repr__(self):
        return f"Layout({', '.join(f'{n}[{c}x{w}]' for n, (_a, c, w) in self.blocks.items())})"

    def columns(self, name: str) -> slice:
        """The columns of block ``name``."""
        start, count, width = self.blocks[name]
        return slice(start, start + count * width)

    def shaped(self, name: str, rows: np.ndarray, start=None) -> np.ndarray:
        """Block ``name`` of host rows (n, width) as (n,), (n, count) or (n, count, width);
        ``start``: where the block begins in ``rows`` (default: its place in the layout)."""
        at, count, width = self.blocks[name]
        start = at if start is None else start
        block = rows[:, start:start + count * width]
        if width > 1:
            return block.reshape(len(rows), count, width) if count > 1 else block.reshape(len(rows), width)
        return block[:, 0] if count == 1 else block

    def view(self, arr) -> "_View":
        """Inside a kernel: the blocks of ndarray argument ``arr`` as attributes."""
        return _View(arr, self)


@ti.data_oriented
class _View:
    def __init__(self, arr, layout: Layout):
        self.arr = arr
        for name, (start, count, width) in layout.blocks.items():
            setattr(self, name, _Block(arr, start, count, width))


@ti.data_oriented
class _Block:
    """One block of a packed array, indexed ``[e, j]`` (``[e]`` when it has one entry)."""

    def __init__(self, arr, start: int, count: int, width: int):
        self.arr = arr
        self.start = start
        self.count = count
        self.width = width

    def __getitem__(self, idx):
        if isinstance(idx, tuple):
            e, j = idx
        else:
            e, j = idx, 0
        if self.width == 1:
            # an element expression: it reads, and an assignment to it writes (Taichi calls its _assign)
            return impl.subscript(None, self.arr, e, self.start + j)
        return self.get(e, j)

    @ti.func
    def get(self, e, j):
        return ti.Vector([self.arr[e, self.start + self.width * j + k] for k in ti.static(range(self.width))])

    @ti.func
    def put(self, e, j, v):
        for k in ti.static(range(self.width)):
            self.arr[e, self.start + self.width * j + k] = v[k]
