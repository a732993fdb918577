"""taichi_quad.rl.cli: every PPOConfig field is a flag with help text, in exactly one group."""
import dataclasses

import pytest

from taichi_quad.rl.cli import parse_config, parser
from taichi_quad.rl.config import GROUPS, PPOConfig, field_docs


def test_every_field_has_help_and_one_group():
    names = [f.name for f in dataclasses.fields(PPOConfig)]
    grouped = [n for g in GROUPS.values() for n in g]
    assert sorted(grouped) == sorted(names) and len(set(grouped)) == len(grouped)
    docs = field_docs(PPOConfig)
    assert set(docs) == set(names) and all(len(d) > 3 for d in docs.values())
    text = " ".join(parser().format_help().split())
    for title in ("run:", "env:", "algorithm:"):
        assert title in text
    assert "'parallel' preset: 'drs-v6'" in text and "a reward preset" in text


def test_flags_parse_into_the_config_and_bad_bools_are_clear_errors(capsys):
    cfg = parse_config(["--envs", "8", "--blind", "true", "--hidden", "32", "32", "--lr", "3e-4"])
    assert cfg.envs == 8 and cfg.blind and cfg.hidden == (32, 32) and cfg.lr == 3e-4
    assert cfg.reward == "drs-v6" and cfg.select_every == 50  # the parallel preset's values
    assert not parse_config(["--progress", "off"]).progress
    with pytest.raises(SystemExit):
        parse_config(["--blind", "maybe"])
    assert "expected true or false" in capsys.readouterr().err
