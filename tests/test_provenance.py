"""Provenance of results: commit, machine, result JSON written atomically with them."""
import json

from taichi_quad import provenance


def test_result_json_carries_its_provenance(tmp_path):
    out = provenance.write_json(tmp_path / "sub" / "r.json", dict(value=3, machine="kept"))
    d = json.loads(out.read_text())
    assert d["value"] == 3 and d["machine"] == "kept"  # the caller's keys win
    assert d["commit"] == provenance.git_commit() and len(d["commit"]) >= 7 and d["date"][:2] == "20"
    assert "cores" in provenance.machine()
    assert not list((tmp_path / "sub").glob("*.tmp"))
    full = provenance.git_commit(short=False)
    assert len(full.split("+")[0]) == 40 and full.startswith(provenance.git_commit().split("+")[0])


def test_bench_parser_shares_arch_and_out():
    ap = provenance.bench_parser("doc", "bench/results/x.json")
    args = ap.parse_args(["--arch", "cpu"])
    assert args.arch == "cpu" and args.out == "bench/results/x.json"
