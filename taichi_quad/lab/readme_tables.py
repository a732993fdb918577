"""Write the result tables in README.md and docs/ from their result files: the seeded tables
from the sweeps' ``summary.json`` files, and the tables of evaluated policies from the JSON
that ``experiments/evaluate_seeds.py`` writes.

A table is a block in a Markdown file between two markers, the first naming the sweeps (folders
under ``experiments/sweeps/``) and, optionally, the rows to show, in order, and ``paper="yes"``
for two more columns with the paper's Table 1 figures of each row (from
``taichi_quad.experiments``), or ``table="levels"`` / ``table="obstacles"`` for a sweep run with
``--eval-levels``: success and falls per difficulty, or pass rates per obstacle size, or
``table="gait"``: each row's gait on the test courses (speed, Froude number, stride CV, duty
factor, cost of transport, time at a joint limit, the dominant gait; rough, or ``terrain=``).
These three take several sweeps too; a row ``sweep:name`` picks that sweep's row where two sweeps hold one
of the same name, and ``terrain="rough"`` (or ``"flat"``) keeps one table of the two::

    <!-- sweep-table sweeps="hard_8M hard_8M_rows" rows="hard_drs hard_blind_drs" -->
    <!-- sweep-table sweeps="vision_d vision_d16" rows="vision_d:vision_seeing vision_d16:vision_seeing" table="levels" terrain="rough" -->
    ...generated; do not edit...
    <!-- /sweep-table -->

    python experiments/readme_tables.py            # rewrite every block in README.md, docs/*.md and the studies' READMEs
    python experiments/readme_tables.py --check    # exit 1 if a block is out of date (the tests run this)

Each row: mean over the trial seeds ± the half-width of the 95 % Student t interval (as the
sweep computed it), per-seed success rates, and the provenance (commit, machine) of its sweep.

An evaluation table names its file (relative to the repository) and, optionally, a label per
checkpoint, in the file's order, separated by ``|``::

    <!-- eval-table file="experiments/shipped/default_course.json" labels="DRS|static" -->
    ...generated; do not edit...
    <!-- /eval-table -->

Each row: one checkpoint's success and falls on the file's rough and flat courses, with the 95 %
Wilson interval over those courses, its speed, and below the table the file's command, commit,
machine and date.  A gait table names ``rl/evaluate.py --out`` files and a label for each::

    <!-- gait-table files="experiments/gait/a.json experiments/gait/b.json" labels="A|B" -->
    <!-- /gait-table -->

one row per file: success and falls on rough / flat courses, and the rough courses' gait (speed,
Froude number, stride CV, duty factor, cost of transport, time at a joint limit, the dominant
gait), with each file's courses and provenance below; a file of ``experiments/evaluate_seeds.py``
gives one row over its training seeds (means ± 95 % t half-widths); ``terrain="flat"`` takes
the gait on the flat courses instead.  In every README.md every table must be
such a block: ``--check`` also fails on a
table row outside one (:func:`loose_tables`).
"""
import argparse
import json
import re
import shlex
import sys
from pathlib import Path

from taichi_quad.experiments import EXPERIMENTS
from taichi_quad.sweep import pct as _pct, status_note

SWEEPS = Path("experiments") / "sweeps"  # below the repository's root (--root; default: the working directory)
BLOCK = re.compile(r"(<!-- sweep-table (?P<args>[^>]*?) -->\n)(?P<body>.*?)(<!-- /sweep-table -->)", re.S)
TABLES = ("rows", "levels", "obstacles", "gait")  # a sweep-table's kinds: one row per experiment, success per difficulty, per obstacle, the gait
EVAL_BLOCK = re.compile(r"(<!-- eval-table (?P<args>[^>]*?) -->\n)(?P<body>.*?)(<!-- /eval-table -->)", re.S)
GAIT_BLOCK = re.compile(r"(<!-- gait-table (?P<args>[^>]*?) -->\n)(?P<body>.*?)(<!-- /gait-table -->)", re.S)


def _args(text: str) -> dict:
    out = {}
    for tok in shlex.split(text):
        if "=" not in tok:
            raise ValueError(f"sweep-table marker: expected key=\"value\", got {tok!r}")
        k, v = tok.split("=", 1)
        if k not in ("sweeps", "rows", "paper", "table", "terrain"):
            raise ValueError(f"sweep-table marker: unknown key {k!r} (known: sweeps, rows, paper, table, terrain)")
        if k == "terrain":
            if v not in ("rough", "flat"):
                raise ValueError(f'sweep-table marker: terrain="rough" or terrain="flat", got {v!r}')
            out[k] = v
            continue
        if k == "table":
            if v not in TABLES:
                raise ValueError(f"sweep-table marker: table= one of {TABLES}, got {v!r}")
            out[k] = v
            continue
        if k == "paper":
            if v not in ("yes", "no"):
                raise ValueError(f'sweep-table marker: paper="yes" or paper="no", got {v!r}')
            out[k] = v == "yes"
            continue
        out[k] = v.split()
    if not out.get("sweeps"):
        raise ValueError("sweep-table marker: sweeps=\"...\" is required")
    return out


def load(sweeps, root=SWEEPS) -> dict:
    """{row name: (row dict, its sweep's summary)} over ``sweeps``, in order; a later sweep's row
    of the same name replaces an earlier one."""
    rows = {}
    for s in sweeps:
        p = Path(root) / s / "summary.json"
        if not p.is_file():
            raise FileNotFoundError(f"{p}: no summary for sweep {s!r} (run experiments/sweep.py --name {s})")
        summary = json.loads(p.read_text())
        for name, r in summary["rows"].items():
            rows[name] = (r, summary)
    return rows


def _paper(name: str, i: int) -> str:
    """The paper's Table 1 "success / fall" of row ``name`` (i = 2 rough, 3 flat), or "-"."""
    fig = EXPERIMENTS[name][i] if name in EXPERIMENTS else None
    return "-" if fig is None else f"{fig[0]} / {fig[1]}"


def render(sweeps, names=None, root=SWEEPS, paper=False) -> str:
    """The Markdown table of rows ``names`` (default: all) of ``sweeps``; with ``paper``, the
    paper's rough and flat success / fall beside each row."""
    rows = load(sweeps, root)
    names = list(rows) if not names else list(names)
    missing = [n for n in names if n not in rows]
    if missing:
        raise KeyError(f"rows {missing} are in none of the sweeps {list(sweeps)}")
    head = ("| experiment | seeds | rough success % | rough falls % | flat success % | flat falls % | "
            + ("paper rough success / falls % | paper flat success / falls % | " if paper else "")
            + "speed m/s | training per trial | per seed, rough / flat success % |")
    rule = "|---|---:|---:|---:|---:|---:|" + ("---:|---:|" if paper else "") + "---:|---:|---|"
    lines = [head, rule]
    used = []
    for n in names:
        r, s = rows[n]
        if s["sweep"] not in [u["sweep"] for u in used]:
            used.append(s)
        sp = r["rough_mean_speed"]
        speed = "-" if sp["mean"] is None else f"{sp['mean']:.2f}"
        per = ", ".join(f"{100 * t['eval_rough_success_rate']:.1f} / {100 * t['eval_flat_success_rate']:.1f}"
                        for t in sorted(r["trials"], key=lambda t: t["seed"]))
        gs, wall = r["global_step"]["mean"], r["train_wall_s"]["mean"]
        train = "-" if gs is None else f"{gs / 1e6:.1f} M steps, {wall / 60:.1f} min"
        lines.append(f"| {r['label']} (`{n}`) | {len(r['seeds'])}{status_note(r)} | {_pct(r['rough_success_rate'])} | "
                     f"{_pct(r['rough_fall_rate'])} | {_pct(r['flat_success_rate'])} | {_pct(r['flat_fall_rate'])} | "
                     + (f"{_paper(n, 2)} | {_paper(n, 3)} | " if paper else "") + f"{speed} | {train} | {per} |")
    src = "; ".join(f"`{s['sweep']}` (commit {s['commit']}, {s['machine']}, {s['date'][:10]}"
                    f"{'' if s.get('complete', True) else ', PARTIAL: trials unfinished'})" for s in used)
    lines += ["", f"Mean ± half-width of the 95 % interval ({used[0]['interval']}); each seed evaluated on "
                  f"its sweep's test courses. Sweeps: {src}. Generated by `python experiments/readme_tables.py`."]
    return "\n".join(lines) + "\n"


def render_levels(sweeps, names=None, root=SWEEPS, table="levels", terrain=None) -> str:
    """The success-against-difficulty tables (``table="levels"``; rough and flat, or only
    ``terrain``) or the per-obstacle pass tables (``"obstacles"``) of rows ``names`` (default:
    all; ``sweep:name`` picks one sweep's row of a name that several hold) of ``sweeps``, run
    with ``--eval-levels``."""
    from taichi_quad.sweep import gait_markdown, levels_markdown, obstacles_markdown

    per = {sw: load([sw], root) for sw in sweeps}  # each summary read once
    merged = {k: v for sw in sweeps for k, v in per[sw].items()}  # a later sweep's row replaces, as load's
    names = list(merged) if not names else list(names)
    picked, used = {}, []
    for n in names:
        sweep, _, name = n.rpartition(":")
        if sweep:
            if sweep not in sweeps:
                raise KeyError(f"row {n!r}: sweep {sweep!r} is not among the marker's sweeps {list(sweeps)}")
            if name not in per[sweep]:
                raise KeyError(f"rows [{n!r}] are not in sweep {sweep!r}")
            r, s = per[sweep][name]
        elif n in merged:
            r, s = merged[n]
        else:
            raise KeyError(f"rows [{n!r}] are in none of the sweeps {list(sweeps)}")
        picked[n] = dict(r, name=name)
        if s["sweep"] not in [u["sweep"] for u in used]:
            used.append(s)
    sub = dict(used[0], rows=picked)
    if table == "levels":
        lines = levels_markdown(sub, (terrain,) if terrain else ("rough", "flat"))
    elif table == "gait":
        lines = gait_markdown(sub, terrain or "rough")
    else:
        lines = obstacles_markdown(sub)
    if not lines:
        how = "their trials' evaluations measured no gait" if table == "gait" else "run them with --eval-levels"
        raise ValueError(f"sweeps {list(sweeps)} have no {table} ({how})")
    src = "; ".join(f"`{s['sweep']}` (commit {s['commit']}, {s['machine']}, {s['date'][:10]}"
                    f"{'' if s.get('complete', True) else ', PARTIAL: trials unfinished'})" for s in used)
    lines = lines[1:] + ["", f"Test courses ({used[0]['interval']}). Sweep{'s' if len(used) > 1 else ''} {src}. "
                             f"Generated by `python experiments/readme_tables.py`."]
    return "\n".join(lines) + "\n"


def _file_args(text: str, marker: str, keys, required, expected: str) -> dict:
    """The key="value" arguments of an eval-table or gait-table marker: only ``keys``, each of
    ``required`` non-empty; an error names the marker and what it expects."""
    out = {}
    for tok in shlex.split(text):
        k, eq, v = tok.partition("=")
        if not eq or k not in keys:
            raise ValueError(f"{marker} marker: expected {expected}, got {tok!r}")
        out[k] = v
    if not all(out.get(k) for k in required):
        raise ValueError(f"{marker} marker: " + " and ".join(f'{k}="..."' for k in required) +
                         (" is" if len(required) == 1 else " are") + " required")
    return out


def _eval_args(text: str) -> dict:
    return _file_args(text, "eval-table", ("file", "labels"), ("file",),
                      'file="..." and optionally labels="a|b"')


def _ci(row, key) -> str:
    lo, hi = row[f"{key}_wilson95"]
    return f"{100 * row[key]:.1f} ({100 * lo:.1f}-{100 * hi:.1f})"


def render_eval(path, labels=None) -> str:
    """The Markdown table of an ``experiments/evaluate_seeds.py`` JSON: one row per checkpoint."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no evaluation (its command is in the README beside the table)")
    d = json.loads(path.read_text())
    rows = d["checkpoints"]
    labels = labels if labels is not None else [r["checkpoint"] for r in rows]
    if len(labels) != len(rows):
        raise ValueError(f"eval-table marker: {len(labels)} labels for the {len(rows)} checkpoints of {path}")
    lines = ["| policy | course | rough success % | rough falls % | flat success % | flat falls % | speed m/s |",
             "|---|---|---:|---:|---:|---:|---:|"]
    for label, r in zip(labels, rows):
        course = r["course"] + (f" ({r['course_kw']})" if r.get("course_kw") else "")
        lines.append(f"| {label} (`{r['checkpoint']}`) | {course} | {_ci(r, 'rough_success_rate')} | "
                     f"{_ci(r, 'rough_fall_rate')} | {_ci(r, 'flat_success_rate')} | {_ci(r, 'flat_fall_rate')} | "
                     f"{r['rough_mean_speed']:.2f} |")
    from taichi_quad.rl.evaluate import EVAL_SEED_BASE, VALIDATION_SEED_BASE

    kind = {EVAL_SEED_BASE: "test", VALIDATION_SEED_BASE: "validation"}.get(d["seed_base"], "")
    lines += ["", f"{d['episodes']} rough + {d['episodes']} flat {kind + ' ' if kind else ''}courses (seed base {d['seed_base']}), "
                  f"deterministic policy; in brackets the 95 % Wilson interval over those courses (one training "
                  f"seed per policy). `{d['command']}` at commit {d['commit']} on {d['machine']}, {d['date'][:10]}. "
                  f"Generated by `python experiments/readme_tables.py`."]
    return "\n".join(lines) + "\n"


def _gait_args(text: str) -> dict:
    a = _file_args(text, "gait-table", ("files", "labels", "terrain"), ("files", "labels"),
                   'files="a.json b.json", labels="a|b" and optionally terrain="flat"')
    if a.get("terrain", "rough") not in ("rough", "flat"):
        raise ValueError(f'gait-table marker: terrain="rough" or "flat", got {a["terrain"]!r}')
    return a


def render_gait_evals(paths, labels, terrain: str = "rough") -> str:
    """One row per ``rl/evaluate.py --out`` JSON: success and falls on rough / flat test
    courses and the gait on ``terrain``'s (medians over episodes), with each file's provenance; an
    ``experiments/evaluate_seeds.py`` JSON gives one row over its training seeds."""
    if len(labels) != len(paths):
        raise ValueError(f"gait-table marker: {len(labels)} labels for {len(paths)} files")
    lines = ["| policy | rough / flat success % | rough / flat falls % | speed m/s | Froude | stride CV | duty factor | "
             "cost of transport | worst joint at a limit % | dominant gait (share of episodes %) |",
             "|---|---:|---:|---:|---:|---:|---:|---:|---:|---|"]
    notes = []
    for label, path in zip(labels, paths):
        path = Path(path)
        if not path.is_file():
            raise FileNotFoundError(f"{path}: no evaluation (its command is in the text beside the table)")
        d = json.loads(path.read_text())
        if "checkpoints" in d:  # experiments/evaluate_seeds.py: one row over its training seeds
            lines.append(_gait_seeds_row(label, path, d, terrain))
            notes.append(f"{label}: {len(d['checkpoints'])} training seeds, {d['episodes']} + {d['episodes']} courses "
                         f"each, seed base {d['seed_base']}, commit {d.get('commit', '?')}, {d.get('machine', '?')}")
            continue
        r, f = d["rough"], d["flat"]
        g = d[terrain].get("gait")
        if not g:
            raise ValueError(f"{path}: no gait in its {terrain} evaluation")
        lines.append(f"| {label} | {100 * r['success_rate']:.1f} / {100 * f['success_rate']:.1f} | "
                     f"{100 * r['fall_rate']:.1f} / {100 * f['fall_rate']:.1f} | {g['speed_median']:.2f} | "
                     f"{g['froude_median']:.2f} | {g['stride_cv_median']:.2f} | {g['duty_mean_median']:.2f} | "
                     f"{g['cost_of_transport_median']:.2f} | {100 * g['at_limit_max_median']:.0f} | "
                     f"{g['dominant_gait']} ({100 * g['dominant_share']:.0f}) |")
        notes.append(f"{label}: {r['episodes']} + {f['episodes']} courses, seed base {d['seed_base']}, "
                     f"commit {d.get('commit', '?')}, {d.get('machine', '?')}")
    lines += ["", f"Deterministic policies; gait medians over the {terrain} episodes (over training seeds: the mean of "
                  "each seed's median ± the 95 % t half-width, and how many seeds have the dominant gait). " +
              "; ".join(notes) + ". Generated by `python experiments/readme_tables.py`."]
    return "\n".join(lines) + "\n"


def _gait_seeds_row(label: str, path, d: dict, terrain: str = "rough") -> str:
    """A gait-table row of an ``experiments/evaluate_seeds.py`` JSON: mean ± t half-width over
    its checkpoints of the success and fall rates and of each gait median."""
    from taichi_quad.sweep import pct, stat

    g = (d.get("gait") or {}).get(terrain)
    if not g:
        raise ValueError(f"{path}: no gait in its {terrain} evaluations (made before experiments/evaluate_seeds.py "
                         "recorded it: run its command again)")
    a = {k: dict(mean=v["mean"], ci95=v["ci95_half"]) for k, v in d["summary"].items()}
    n = len(d["checkpoints"])
    return (f"| {label} ({n} seeds) | {pct(a['rough_success_rate'])} / {pct(a['flat_success_rate'])} | "
            f"{pct(a['rough_fall_rate'])} / {pct(a['flat_fall_rate'])} | {stat(g['speed_median'])} | "
            f"{stat(g['froude_median'])} | {stat(g['stride_cv_median'])} | {stat(g['duty_mean_median'])} | "
            f"{stat(g['cost_of_transport_median'])} | {stat(g['at_limit_max_median'], 0, 100)} | "
            f"{g['dominant_gait']} ({g['seeds_with_it']} of {n} seeds; {stat(g['dominant_share'], 0, 100)}) |")


def update_text(text: str, root=SWEEPS, repo=None) -> str:
    """``text`` with every table block regenerated: sweep tables from ``root`` (the sweeps'
    folder), evaluation tables from files relative to ``repo`` (default: two levels above root)."""
    repo = Path(root).parent.parent if repo is None else Path(repo)

    def sub(m):
        a = _args(m.group("args"))
        if "terrain" in a and a.get("table") not in ("levels", "gait"):
            raise ValueError('sweep-table marker: terrain= goes with table="levels" or table="gait" only')
        if a.get("table", "rows") != "rows":
            return m.group(1) + render_levels(a["sweeps"], a.get("rows"), root, a["table"], a.get("terrain")) + m.group(4)
        return m.group(1) + render(a["sweeps"], a.get("rows"), root, a.get("paper", False)) + m.group(4)

    def sub_eval(m):
        a = _eval_args(m.group("args"))
        labels = a["labels"].split("|") if a.get("labels") else None
        return m.group(1) + render_eval(repo / a["file"], labels) + m.group(4)

    def sub_gait(m):
        a = _gait_args(m.group("args"))
        return m.group(1) + render_gait_evals([repo / f for f in a["files"].split()], a["labels"].split("|"),
                                              a.get("terrain", "rough")) + m.group(4)

    return GAIT_BLOCK.sub(sub_gait, EVAL_BLOCK.sub(sub_eval, BLOCK.sub(sub, text)))


def loose_tables(text: str) -> list:
    """Line numbers (1-based) of Markdown table rows outside every generated block."""
    spans = [m.span() for b in (BLOCK, EVAL_BLOCK, GAIT_BLOCK) for m in b.finditer(text)]
    out, at = [], 0
    for i, line in enumerate(text.splitlines(keepends=True), 1):
        if line.lstrip().startswith("|") and not any(a <= at < b for a, b in spans):
            out.append(i)
        at += len(line)
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("files", nargs="*", help="Markdown files (default: README.md, docs/*.md, experiments/**/README.md)")
    ap.add_argument("--check", action="store_true", help="change nothing; exit 1 if a block is out of date")
    ap.add_argument("--root", default=".", help="the repository: README.md, docs/ and experiments/sweeps/ below it")
    args = ap.parse_args(argv)
    root = Path(args.root)
    files = [Path(f) for f in args.files] or [root / "README.md", *sorted((root / "docs").glob("*.md")),
                                              *sorted((root / "experiments").glob("**/README.md"))]
    stale = []
    for f in files:
        text = f.read_text()
        try:
            new = update_text(text, root / SWEEPS, root)
        except (ValueError, KeyError, FileNotFoundError) as e:
            print(f"{f}: {e}", file=sys.stderr)
            return 2
        loose = loose_tables(text) if f.name == "README.md" else []
        if loose and args.check:
            print(f"{f}: table rows outside a generated block, lines {loose[:5]} (every README table is generated)",
                  file=sys.stderr)
            return 1
        if new != text:
            stale.append(f)
            if not args.check:
                f.write_text(new)
    for f in stale:
        print(f"{'out of date' if args.check else 'rewrote'}: {f}")
    return 1 if (args.check and stale) else 0


if __name__ == "__main__":
    sys.exit(main())
