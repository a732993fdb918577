"""Where a result came from: the git commit, the machine, the date; writing result JSON with
them; and the shared preamble of the benchmark scripts (``bench/``)."""
import argparse
import json
import os
import platform
import subprocess
import time
from pathlib import Path
from typing import Optional, Tuple

ROOT = Path(__file__).resolve().parents[1]  # the repository, for an editable install


def git_commit(short: bool = True, root=None) -> str:
    """The commit of this checkout, or of the one at ``root`` ("unknown" outside a git
    checkout); "+dirty" when its package's files changed."""
    root = ROOT if root is None else root
    try:
        args = ["git", "rev-parse"] + (["--short"] if short else []) + ["HEAD"]
        commit = subprocess.check_output(args, cwd=root, text=True, stderr=subprocess.DEVNULL).strip()
        dirty = subprocess.run(["git", "diff", "--quiet", "HEAD", "--", "taichi_quad"], cwd=root,
                               stderr=subprocess.DEVNULL).returncode != 0
        return commit + ("+dirty" if dirty else "")
    except Exception:
        return "unknown"


def machine() -> str:
    """CPU model and core count, e.g. "Intel(R) Xeon(R) Processor, 2 cores"."""
    cpu = platform.processor() or platform.machine()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return f"{cpu}, {os.cpu_count()} cores"


def gpu_name() -> Optional[str]:
    """The first CUDA GPU's name (via nvidia-smi), or None."""
    try:
        out = subprocess.check_output(["nvidia-smi", "--query-gpu=name", "--format=csv,noheader"], text=True,
                                      stderr=subprocess.DEVNULL, timeout=10)
        return out.strip().splitlines()[0] or None
    except Exception:
        return None


def cpu_times() -> Optional[Tuple[int, int]]:
    """(all, steal): the CPUs' time counters from ``/proc/stat`` (Linux), in clock ticks, or
    None elsewhere.  Steal is the time the hypervisor ran something else while this VM wanted
    a CPU: on the shared dev box it varies from hour to hour and slows every wall-clock figure."""
    try:
        with open("/proc/stat") as f:
            fields = f.readline().split()
        if fields[0] != "cpu":
            return None
        vals = [int(x) for x in fields[1:9]]  # user nice system idle iowait irq softirq steal
        return sum(vals), (vals[7] if len(vals) > 7 else 0)
    except (OSError, ValueError, IndexError):
        return None


def steal_fraction(since: Optional[Tuple[int, int]], now: Optional[Tuple[int, int]] = None) -> Optional[float]:
    """The fraction of CPU time stolen by the hypervisor between two :func:`cpu_times`
    readings (``now``: read now), or None where unknown."""
    now = cpu_times() if now is None else now
    if since is None or now is None or now[0] <= since[0]:
        return None
    return (now[1] - since[1]) / (now[0] - since[0])


_CPU_AT_IMPORT = cpu_times()


def provenance(**extra) -> dict:
    """machine, commit and date (plus ``extra``) for a result file; ``cpu_steal``: the fraction
    of CPU time the hypervisor stole since this module was imported (about the process's
    lifetime; None where /proc/stat is missing)."""
    return dict(machine=machine(), commit=git_commit(), date=time.strftime("%Y-%m-%d %H:%M:%S"),
                cpu_steal=steal_fraction(_CPU_AT_IMPORT), **extra)


def write_json(path, data: dict, indent: int = 1) -> Path:
    """Write ``data`` with its provenance (keys added unless present) to ``path``, atomically."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    full = {**provenance(), **data}
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps(full, indent=indent))
    os.replace(tmp, path)
    return path


def write_report(path, data: dict, md: str) -> Path:
    """:func:`write_json` of ``data`` to ``path`` and the Markdown ``md`` beside it (``.md``);
    prints the Markdown and where both went."""
    path = write_json(path, data)
    path.with_suffix(".md").write_text(md)
    print(md)
    print(f"wrote {path} and .md")
    return path


_CHILD_RESULT = "RESULT "


def child_result(data: dict) -> None:
    """Print a benchmark's child process's result, one JSON line that :func:`run_child` reads."""
    print(_CHILD_RESULT + json.dumps(data), flush=True)


def run_child(cmd, timeout: float, env=None) -> dict:
    """Run a benchmark's child process ``cmd`` (a fresh interpreter: cold imports, its own
    Taichi runtime; ``env``: its environment, default this one's) and return the last result it
    printed with :func:`child_result`; a non-zero exit or no result raises, with the ends of its
    output."""
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout, env=env)
    lines = [ln for ln in r.stdout.splitlines() if ln.startswith(_CHILD_RESULT)]
    if r.returncode or not lines:
        raise RuntimeError(f"child {cmd} failed ({r.returncode}):\n{r.stdout[-3000:]}\n{r.stderr[-3000:]}")
    return json.loads(lines[-1][len(_CHILD_RESULT):])


def bench_parser(doc: str, out: str) -> argparse.ArgumentParser:
    """The shared start of a benchmark's command line: ``--arch cpu|gpu`` and ``--out``."""
    ap = argparse.ArgumentParser(description=doc, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--arch", default="cpu", choices=["cpu", "gpu"])
    ap.add_argument("--out", default=out, help=f"result JSON (default {out})")
    return ap


def bench_start(args, **init_kw) -> dict:
    """Initialise Taichi for a benchmark (``args.arch``) and return the result dict's header."""
    from .runtime import init

    init(args.arch, **init_kw)
    head = provenance(arch=args.arch)
    if args.arch == "gpu":
        head["gpu"] = gpu_name()
    return head
