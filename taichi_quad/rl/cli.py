"""The trainer's command line: :func:`parse_config` turns ``python rl/ppo.py`` flags into a
:class:`~taichi_quad.rl.config.PPOConfig`.  Every field is a flag, in the ``--help`` section of
its group, with its docstring as the help; with ``--resume``, the checkpoint's config is the base."""
import argparse
from dataclasses import fields

from .checkpoint import find_resumable, load_checkpoint
from .config import GROUP_TITLES, GROUPS, PRESETS, PPOConfig, field_docs, preset_config


def _bool(s: str) -> bool:
    v = s.lower()
    if v in ("1", "true", "yes", "on"):
        return True
    if v in ("0", "false", "no", "off"):
        return False
    raise argparse.ArgumentTypeError(f"expected true or false, got {s!r}")


def parser(description: str = "") -> argparse.ArgumentParser:
    """The argument parser of :func:`parse_config`: a flag per field, every default None (not
    given), grouped as :data:`~taichi_quad.rl.config.GROUPS`."""
    p = argparse.ArgumentParser(description=description or __doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    docs = field_docs(PPOConfig)
    by_name = {f.name: f for f in fields(PPOConfig)}
    for group, names in GROUPS.items():
        g = p.add_argument_group(GROUP_TITLES[group])
        for name in names:
            f = by_name[name]
            flag = "--" + f.name.replace("_", "-")
            default = f.default
            preset = PRESETS["parallel"].get(name, default)
            shown = f"default: {default!r}" if preset == default else f"'parallel' preset: {preset!r}; field default {default!r}"
            help_text = f"{docs.get(name, '')} ({shown})".replace("%", "%%")
            if f.type in (bool, "bool"):
                g.add_argument(flag, type=_bool, default=None, metavar="BOOL", help=help_text)
            elif f.name == "hidden":
                g.add_argument(flag, type=int, nargs="+", default=None, metavar="N", help=help_text)
            else:
                typ = {"int": int, "float": float, "str": str}.get(f.type if isinstance(f.type, str) else f.type.__name__,
                                                                  str)
                g.add_argument(flag, type=typ, default=None, help=help_text)
    return p


def parse_config(argv=None, description: str = "") -> PPOConfig:
    """CLI -> PPOConfig: the preset's values first, then any flag given explicitly.  With
    ``--resume``: the checkpoint's config first (but for ``progress`` and ``arch``), then the flags."""
    p = parser(description)
    args = vars(p.parse_args(argv))
    preset = args.get("preset") or PPOConfig.preset
    if preset not in PRESETS:
        p.error(f"--preset: expected one of {sorted(PRESETS)}")
    kw = {k: (tuple(v) if k == "hidden" else v) for k, v in args.items() if v is not None and k != "preset"}
    if kw.get("resume"):
        # a resume trains on with the checkpoint's config: every option not given on the command
        # line is the checkpoint's (not today's default), so an older run resumes as it was made
        stored = load_checkpoint(find_resumable(kw["resume"]))["config"]
        base = {k: v for k, v in stored.items() if k not in ("resume", "progress", "arch")}
        if args.get("preset"):
            base["preset"] = args["preset"]
        cfg = PPOConfig.from_dict({**base, **kw})
    else:
        cfg = preset_config(preset, **kw)
    try:
        cfg.validate()
    except ValueError as e:
        p.error(str(e))
    return cfg
