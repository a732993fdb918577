"""taichi_quad.stats against values computed by hand from the textbook formulas."""
import math

import pytest

from taichi_quad.stats import T975, t_interval, wilson


def test_t_interval():
    m, h, n = t_interval([0.9, 0.95, 1.0])
    assert n == 3 and m == pytest.approx(0.95) and h == pytest.approx(4.303 * 0.05 / 3 ** 0.5)
    assert t_interval([0.5]) == (0.5, None, 1) and t_interval([]) == (None, None, 0)
    assert t_interval([1.0] * 40)[1] == 0.0 and len(T975) == 30


def test_wilson():
    lo, hi = wilson(5, 10)  # p = 0.5, n = 10: 0.5 -+ 1.96 sqrt(0.025 + 0.0096) / 1.384
    assert lo == pytest.approx(0.2366, abs=1e-4) and hi == pytest.approx(0.7634, abs=1e-4)
    lo, hi = wilson(0, 20)  # never below 0, and above 0 at the top end
    assert lo == pytest.approx(0.0, abs=1e-12) and hi == pytest.approx(0.1611, abs=1e-4)
    assert all(math.isnan(x) for x in wilson(0, 0))
