"""taichi_quad.packed: named blocks of a flat per-env array, read and written in kernels."""
import numpy as np
import pytest
import taichi as ti

from taichi_quad.packed import Layout

LAYOUT = Layout([("q", 3, 1), ("v", 2, 2), ("f", 1, 3), ("flag", 2, 1, "i")])


@ti.kernel
def _fill(a: ti.types.ndarray()):
    S = ti.static([LAYOUT.view(a)])[0]
    for e in range(a.shape[0] // ti.static(LAYOUT.width)):
        for i in range(3):
            S.q[e, i] = 10.0 * e + i
        S.v.put(e, 1, ti.Vector([e + 0.5, -1.0]))
        S.f.put(e, 0, ti.Vector([1.0, 2.0, 3.0]) * e)
        if S.q[e, 2] > 11.0:  # an integer block: assignment stores, a read is an integer
            S.flag[e, 1] = S.flag[e, 0] + 7
        S.q[e, 0] = S.v[e, 1][0] + S.f[e][2]


@ti.kernel
def _augassign_int(a: ti.types.ndarray()):
    S = ti.static([LAYOUT.view(a)])[0]
    for e in range(a.shape[0] // ti.static(LAYOUT.width)):
        S.flag[e, 0] += 1


def test_blocks_read_and_write_in_kernels_and_come_back_shaped(f32):
    assert LAYOUT.width == 3 + 4 + 3 + 2
    arr = LAYOUT.allocate(3, ti.f32)
    _fill(arr)
    rows = arr.to_numpy().reshape(3, LAYOUT.width)
    assert LAYOUT.rows(arr.to_numpy()) == 3
    q, v, f, flag = (LAYOUT.shaped(n, rows) for n in ("q", "v", "f", "flag"))
    assert q.shape == (3, 3) and v.shape == (3, 2, 2) and f.shape == (3, 3) and flag.shape == (3, 2)
    e = np.arange(3)
    np.testing.assert_array_equal(q[:, 1:], np.stack([10.0 * e + 1, 10.0 * e + 2], 1))
    np.testing.assert_array_equal(q[:, 0], e + 0.5 + 3.0 * e)
    np.testing.assert_array_equal(v[:, 1], np.stack([e + 0.5, -np.ones(3)], 1))
    np.testing.assert_array_equal(v[:, 0], 0.0)
    np.testing.assert_array_equal(f, np.outer(e, [1.0, 2.0, 3.0]))
    assert flag.dtype == np.int32 and flag[:, 0].tolist() == [0, 0, 0] and flag[:, 1].tolist() == [0, 7, 7]
    np.testing.assert_array_equal(rows[:, LAYOUT.columns("flag")], flag)


def test_bad_layouts_and_augmented_integer_assignment_are_errors(f32):
    with pytest.raises(ValueError, match="twice"):
        Layout([("a", 1, 1), ("a", 2, 1)])
    with pytest.raises(ValueError, match="count >= 1"):
        Layout([("a", 0, 1)])
    with pytest.raises(ValueError, match="kind"):
        Layout([("a", 2, 2, "i")])
    assert Layout([("a", 2, 1)]) == Layout([("a", 2, 1)]) != Layout([("a", 2, 1, "i")])
    lay = Layout([("a", 2, 1), ("b", 3, 2)])
    assert lay.block("b") == (2, 3, 2) and lay.start("b") == 2 and lay.columns("b") == slice(2, 8)
    with pytest.raises(ValueError, match="unknown 'c'; known: a, b"):
        lay.columns("c")
    with pytest.raises(Exception, match="plain assignment"):
        _augassign_int(LAYOUT.allocate(1, ti.f32))
