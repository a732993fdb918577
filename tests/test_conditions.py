"""taichi_quad.lab.conditions (python experiments/challenging/conditions.py): evaluation-only conditions parse into config changes,
and bad ones are clear errors before anything compiles."""
import subprocess
import sys
from pathlib import Path

import pytest

from taichi_quad.lab import conditions as cond

ROOT = Path(__file__).resolve().parents[1]


def test_conditions_parse_and_apply():
    from taichi_quad.rl.config import PPOConfig

    assert cond.parse_condition("as trained") == {}
    assert cond.parse_condition("blinded") == {"blind": True}
    assert cond.parse_condition("blinded, steps=1125") == {"blind": True, "max_episode_steps": 1125}
    cfg = PPOConfig(env_kw="foo=1")
    c = cond.apply(cfg, cond.parse_condition("blinded,steps=1125"))
    assert c.blind is True and c.env_kw == "foo=1,max_episode_steps=1125"
    assert cond.apply(cfg, {}) == cfg
    assert cond.apply(PPOConfig(), {"max_episode_steps": 900}).env_kw == "max_episode_steps=900"


@pytest.mark.parametrize("bad, msg", [("steps=0", "positive whole number"), ("steps=ten", "positive whole number"),
                                      ("deaf", "unknown part 'deaf'")])
def test_bad_conditions_are_clear_errors(bad, msg):
    with pytest.raises(ValueError, match=msg):
        cond.parse_condition(bad)


def test_cli_rejects_bad_input_before_compiling(tmp_path):
    script = ROOT / "experiments" / "challenging" / "conditions.py"
    r = subprocess.run([sys.executable, str(script), "policies/drs.pt", "--condition", "deaf", "--out",
                        str(tmp_path / "x.json")], capture_output=True, text=True, cwd=ROOT)
    assert r.returncode == 2 and "unknown part 'deaf'" in r.stderr
    r = subprocess.run([sys.executable, str(script), "no/such.pt", "--out", str(tmp_path / "x.json")],
                       capture_output=True, text=True, cwd=ROOT)
    assert r.returncode == 2 and "does not exist" in r.stderr
    assert not (tmp_path / "x.json").exists()
