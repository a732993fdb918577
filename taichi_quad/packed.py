"""Per-env state packed into the rows of one Taichi ndarray: env e's ``width`` values at
``[e * width, (e + 1) * width)`` of a flat array.

The simulator keeps its per-env state in a few ndarrays passed to its kernels as arguments,
not in fields: a kernel compiled for one env count then serves every other (an ndarray's shape
is a run-time argument, a field's is part of the compiled kernel), and Taichi's offline cache
reuses it across processes (``bench/compile_once.py`` measures both).  Few arrays, because each
ndarray argument of a launch costs about as much as the launch itself (docs/throughput.md).

The array is flat (one dimension) and the row width a compile-time constant: the address of
an element is then base + a constant offset from the env's row, where a 2-D ndarray's would
multiply by its run-time row stride, loaded from the launch's arguments at each access (the
physics kernel ran 0.85x as fast that way, at N = 512).

A :class:`Layout` names consecutive column blocks of a row: ``count`` entries of
``width`` columns each (``width`` 1: scalars; > 1: vectors), of floats or (kind ``"i"``) of
integers kept as floats (exact below 2**24: flags, counts and indices here), so that one array
holds both and a launch takes one argument for them.  Inside a kernel,
``Layout.view(arr)`` gives an object whose attributes read and write the blocks with the
syntax of a field::

    S = ti.static([LAYOUT.view(F)])[0]   # in the kernel (ti.static: built once, at compile time)
    S.q[e, i] = S.q[e, i] + 1.0          # scalar block: an element, read or written
    v = S.anchor[e, c]                   # vector block: a ti.Vector (read)
    S.anchor.put(e, c, v)                # vector block: written
    S.body_force[e]                      # a block of one entry: the env index alone

Offsets are compile-time constants; the env index and the entry index may be run-time values.
``Layout.rows(arr)`` is the number of envs (rows) of a flat host array; in a kernel,
``arr.shape[0] // ti.static(layout.width)``.
"""
from typing import Dict, Sequence, Tuple

import numpy as np
import taichi as ti
from taichi.lang import impl
from taichi.lang.expr import Expr


class Layout:
    """Named column blocks ``(name, count, width)`` of a packed per-env array."""

    def __init__(self, blocks: Sequence[tuple]):
        """``blocks``: ``(name, count, width)`` or ``(name, count, width, kind)``, kind ``"f"``
        (floats, the default) or ``"i"`` (integers)."""
        self.blocks: Dict[str, Tuple[int, int, int]] = {}
        self.kinds: Dict[str, str] = {}
        at = 0
        for name, count, width, *kind in blocks:
            kind = kind[0] if kind else "f"
            if kind not in ("f", "i") or (kind == "i" and width != 1):
                raise ValueError(f"layout: block {name!r}: kind 'f', or 'i' with width 1, got {kind!r}, {width}")
            self.kinds[name] = kind
            if name in self.blocks:
                raise ValueError(f"layout: block {name!r} given twice")
            if count < 1 or width < 1:
                raise ValueError(f"layout: block {name!r} needs count >= 1 and width >= 1, got {count}, {width}")
            self.blocks[name] = (at, int(count), int(width))
            at += count * width
        self.width = at
        self._key = tuple((n,) + b + (self.kinds[n],) for n, b in self.blocks.items())

    def __hash__(self):
        return hash(self._key)

    def __eq__(self, other):
        return isinstance(other, Layout) and self._key == other._key

    def __repr__(self):
        return f"Layout({', '.join(f'{n}[{c}x{w}]' for n, (_a, c, w) in self.blocks.items())})"

    def block(self, name: str) -> Tuple[int, int, int]:
        """``(start, count, width)`` of block ``name``; a ``ValueError`` naming the blocks if
        there is none."""
        if name not in self.blocks:
            raise ValueError(f"block: unknown {name!r}; known: {', '.join(self.blocks)}")
        return self.blocks[name]

    def start(self, name: str) -> int:
        """The first column of block ``name``."""
        return self.block(name)[0]

    def columns(self, name: str) -> slice:
        """The columns of block ``name``."""
        start, count, width = self.block(name)
        return slice(start, start + count * width)

    def shaped(self, name: str, rows: np.ndarray, start=None) -> np.ndarray:
        """Block ``name`` of host rows (n, width) as (n,), (n, count) or (n, count, width);
        ``start``: where the block begins in ``rows`` (default: its place in the layout)."""
        at, count, width = self.blocks[name]
        start = at if start is None else start
        block = rows[:, start:start + count * width]
        if width > 1:
            return block.reshape(len(rows), count, width) if count > 1 else block.reshape(len(rows), width)
        if self.kinds[name] == "i":
            block = block.astype(np.int32)
        return block[:, 0] if count == 1 else block

    def view(self, arr) -> "_View":
        """Inside a kernel: the blocks of the flat ndarray argument ``arr`` as attributes."""
        return _View(arr, self)

    def tape_view(self, arr) -> "_View":
        """Inside a kernel: the blocks of the 3-D ndarray argument ``arr`` (steps, envs, width),
        indexed ``[t, e, j]`` (``[t, e]`` for a block of one entry)."""
        return _View(arr, self, tape=True)

    def allocate_tape(self, steps: int, n: int, dtype, needs_grad: bool = False):
        """A (steps, n, width) Taichi ndarray of zeros (with a gradient, if asked)."""
        return ti.ndarray(dtype, (steps, n, self.width), needs_grad=needs_grad)

    def rows(self, arr):
        """The number of rows (envs) of the flat host array ``arr``."""
        return arr.shape[0] // self.width

    def allocate(self, n: int, dtype):
        """A flat Taichi ndarray of ``n`` zero rows."""
        return ti.ndarray(dtype, (n * self.width,))


@ti.data_oriented
class _View:
    def __init__(self, arr, layout: Layout, tape: bool = False):
        self.arr = arr
        block = _TapeBlock if tape else _Block
        for name, (start, count, width) in layout.blocks.items():
            setattr(self, name, block(arr, start, count, width, layout.width, layout.kinds[name]))


@ti.data_oriented
class _Block:
    """One block of a packed array, indexed ``[e, j]`` (``[e]`` when it has one entry)."""

    def __init__(self, arr, start: int, count: int, width: int, row: int, kind: str = "f"):
        self.arr = arr
        self.start = start
        self.count = count
        self.width = width
        self.row = row  # the layout's row width
        self.kind = kind

    def __getitem__(self, idx):
        if isinstance(idx, tuple):
            e, j = idx
        else:
            e, j = idx, 0
        if self.width == 1:
            # an element expression: it reads, and an assignment to it writes (Taichi calls its _assign)
            ref = impl.subscript(None, self.arr, e * self.row + self.start + j)
            return _IntRef(ref) if self.kind == "i" else ref
        return self.get(e, j)

    @ti.func
    def get(self, e, j):
        return ti.Vector([self.arr[e * self.row + self.start + self.width * j + k] for k in ti.static(range(self.width))])

    @ti.func
    def put(self, e, j, v):
        for k in ti.static(range(self.width)):
            self.arr[e * self.row + self.start + self.width * j + k] = v[k]


@ti.data_oriented
class _TapeBlock:
    """One block of a (steps, envs, width) array, indexed ``[t, e, j]`` (``[t, e]`` when it
    has one entry)."""

    def __init__(self, arr, start: int, count: int, width: int, row: int, kind: str = "f"):
        self.arr = arr
        self.start = start
        self.count = count
        self.width = width
        self.kind = kind

    def __getitem__(self, idx):
        if len(idx) == 3:
            t, e, j = idx
        else:
            (t, e), j = idx, 0
        if self.width == 1:
            ref = impl.subscript(None, self.arr, t, e, self.start + j)
            return _IntRef(ref) if self.kind == "i" else ref
        return self.get(t, e, j)

    @ti.func
    def get(self, t, e, j):
        return ti.Vector([self.arr[t, e, self.start + self.width * j + k] for k in ti.static(range(self.width))])

    @ti.func
    def put(self, t, e, j, v):
        for k in ti.static(range(self.width)):
            self.arr[t, e, self.start + self.width * j + k] = v[k]


class _IntRef(Expr):
    """An integer element kept in a float array: it reads as the integer, and an assignment
    stores the float."""

    def __init__(self, ref):
        self._ref = ref
        super().__init__(ti.cast(ref, ti.i32))

    def _assign(self, other):
        return self._ref._assign(ti.cast(other, ti.lang.impl.get_runtime().default_fp))

    def _augassign(self, other, op):
        raise NotImplementedError("an integer block element takes plain assignment only (x = x + 1)")
