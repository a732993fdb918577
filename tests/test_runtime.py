"""taichi_quad.runtime: tq.init's memo of Taichi's Python frontend (memoise_frontend): every text it
serves equals the one Taichi would build, kernels compute the same, compile errors still point
at the right line, and it can be turned off; and shutdown(), which writes the compiled kernels to
Taichi's cache in a process that will be killed rather than exit."""
import inspect
import subprocess
import sys

import numpy as np
import pytest
import taichi as ti

import taichi_quad as tq
from taichi_quad import runtime
from taichi.lang.ast import ast_transformer_utils as atu
from taichi.lang import kernel_impl


@ti.func
def _leaf(x):
    y = x * 2.0
    if y > 1.0:
        y -= 1.0
    return y


@ti.func
def _branch(x):
    s = 0.0
    for k in ti.static(range(3)):  # _leaf inlined 3 times per call site
        s += _leaf(x + k)
    return s


def _kernels():
    out = ti.field(ti.f32, shape=4)

    @ti.kernel
    def k():
        for i in out:
            v = _branch(ti.cast(i, ti.f32))
            if i > 1:
                v += _branch(v)  # a second call site of the same funcs
            out[i] = v

    return out, k


def _reference(i):
    leaf = lambda x: 2 * x - 1 if 2 * x > 1 else 2 * x  # noqa: E731
    branch = lambda x: sum(leaf(x + k) for k in range(3))  # noqa: E731
    v = branch(float(i))
    return v + branch(v) if i > 1 else v


def test_memo_serves_taichis_own_texts_and_the_kernel_computes_the_same():
    tq.init(arch="cpu", offline_cache=False)
    memo_pos = atu.ASTTransformerContext.get_pos_info
    assert hasattr(memo_pos, "memo"), "tq.init did not install the memo"
    calls, hits = [0], [0]

    def checked(self, node):
        before = len(memo_pos.memo)
        text = memo_pos(self, node)
        calls[0] += 1
        hits[0] += len(memo_pos.memo) == before
        assert text == runtime._ORIGINAL["pos"](self, node), (type(node).__name__, node.lineno)
        return text

    atu.ASTTransformerContext.get_pos_info = checked
    try:
        out, k = _kernels()
        k()
    finally:
        atu.ASTTransformerContext.get_pos_info = memo_pos
    assert calls[0] > 0 and hits[0] > calls[0] // 3, (calls, hits)  # the memo was used, and often
    np.testing.assert_allclose(out.to_numpy(), [_reference(i) for i in range(4)], rtol=1e-6)
    # the memoised source lines are what inspect reads, and a caller cannot edit the memo's copy
    src, start = kernel_impl.getsourcelines(_leaf.func.func)
    assert (src, start) == inspect.getsourcelines(_leaf.func.func)
    src.append("junk")
    assert kernel_impl.getsourcelines(_leaf.func.func)[0][-1] != "junk"


@ti.func
def _broken(x):
    return x + no_such_name  # noqa: F821


def _compile_error():
    out = ti.field(ti.f32, shape=2)

    @ti.kernel
    def k():
        for i in out:
            out[i] = _broken(1.0) + _broken(2.0)

    with pytest.raises(ti.TaichiNameError) as err:
        k()
    return str(err.value)


def test_compile_errors_point_at_the_same_line_with_and_without_the_memo():
    tq.init(arch="cpu", offline_cache=False, frontend_memo=False)
    assert not hasattr(atu.ASTTransformerContext.get_pos_info, "memo")  # Taichi's own again
    plain = _compile_error()
    tq.init(arch="cpu", offline_cache=False)
    assert hasattr(atu.ASTTransformerContext.get_pos_info, "memo")
    memo = _compile_error()
    line = inspect.getsourcelines(_broken.func.func)[1] + 2
    assert f'line {line}, in _broken' in memo and "no_such_name" in memo and "^" in memo
    assert memo == plain


_KILLED = """
import os, sys
import taichi as ti
import taichi_quad as tq
tq.init(arch="cpu", offline_cache_file_path=sys.argv[1])
x = ti.field(ti.f32, shape=3)

@ti.kernel
def fill():
    for i in x:
        x[i] = i * 0.5

fill()
assert x.to_numpy().tolist() == [0.0, 0.5, 1.0]
if sys.argv[2] == "shutdown":
    tq.runtime.shutdown()
os._exit(0)  # as a killed worker: no interpreter exit, no atexit
"""


def _kernel_files(folder):
    return [p for p in folder.rglob("*") if p.is_file()] if folder.exists() else []


@pytest.mark.parametrize("shutdown", [False, True])
def test_shutdown_writes_the_kernel_cache_of_a_process_that_is_killed(tmp_path, shutdown):
    cache, script = tmp_path / "ticache", tmp_path / "killed.py"  # Taichi reads a kernel's source file
    script.write_text(_KILLED)
    r = subprocess.run([sys.executable, str(script), str(cache), "shutdown" if shutdown else "no"],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stdout + r.stderr
    files = _kernel_files(cache)
    if shutdown:
        assert files and sum(p.stat().st_size for p in files) > 1000, files
    else:  # Taichi's own behaviour, which shutdown() exists for: nothing written
        assert not files, files


_REINIT = """
import numpy as np
import taichi_quad as tq
kept = []
for fp64 in (False, True, False, True):
    tq.init("cpu", fp64=fp64)
    sim = tq.Simulator(3)
    sim.set_state(np.tile(sim.model.stance_q(*tq.config.DEFAULT_STANCE, height_above=0.2, x=0.0), (3, 1)))
    sim.step()
    assert np.isfinite(sim.lidar()).all() and sim.get_state()[0].dtype == (np.float64 if fp64 else np.float32)
    kept.append(sim)  # simulators of earlier runtimes stay alive, as a test module's would
print("ok")
"""


def test_simulators_work_after_taichi_is_initialised_again():
    """The simulators' shared kernels start afresh at each ``tq.init``, and simulators of an
    earlier runtime may stay alive (the shared table once held Taichi's C++ program past its
    ``ti.init``, and a later launch crashed, in most runs: hence several inits, in a child)."""
    r = subprocess.run([sys.executable, "-c", _REINIT], capture_output=True, text=True, timeout=600)
    assert r.returncode == 0 and r.stdout.strip().endswith("ok"), (r.returncode, r.stdout[-2000:], r.stderr[-2000:])
