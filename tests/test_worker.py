"""One behaviour everywhere: `python -m mannavisa.worker` under the bundled
mpiexec checks its input and refuses an earlier run exactly like
`mannavisa run`, says in one line why a launcher option does not apply,
and writes the stats.json `run` writes; `render` and `run` write one
stats.json schema and print the summary and the output path."""
from __future__ import annotations

import json
import subprocess
import sys

import pytest

import runutil as U
from mannavisa.stats import TOP_KEYS

SETS = (*U.SMALL, "system.manna_nodes=4")
needs_mpiexec = pytest.mark.skipif(not U.mpiexec().exists(),
                                   reason="no mpiexec next to the Python interpreter")


@pytest.fixture(scope="module")
def ref(tmp_path_factory):
    """`mannavisa run --embedded` of the small stereo config, once: (out, result)."""
    out = tmp_path_factory.mktemp("ref") / "out"
    # a process of its own: its summary is compared with the worker's, row by
    # row (in this process it would count the compiles of earlier tests)
    res = U.run_job("stereo", out, *SETS, embedded=True)
    assert res.returncode == 0, res
    return out, res


def worker(np_: int, *args: str, timeout: float = 150.0) -> U.Result:
    """mpiexec -n NP python -m mannavisa.worker ARGS (the user's own launcher)."""
    import time
    cmd = [str(U.mpiexec()), "-n", str(np_), sys.executable, "-m", "mannavisa.worker", *args]
    t0 = time.monotonic()
    p = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout, env=U.loopback_env(),
                       cwd=U.ROOT, stdin=subprocess.DEVNULL)
    return U.Result(p, time.monotonic() - t0)


def test_worker_help_says_what_it_is():
    p = subprocess.run([sys.executable, "-m", "mannavisa.worker", "--help"], capture_output=True, text=True,
                       timeout=60, env=U.child_env())
    assert p.returncode == 0
    assert p.stdout.startswith("usage: python -m mannavisa.worker ")
    assert "mannavisa run" not in p.stdout.splitlines()[0]
    assert "One rank of a distributed" in p.stdout
    for opt in ("--np", "--embedded", "--timeout"):
        line = next(ln for ln in p.stdout.splitlines() if ln.strip().startswith(opt))
        assert "ignored:" in line, line


@pytest.mark.mpi
@needs_mpiexec
def test_worker_refuses_an_earlier_run_like_run(tmp_path, ref):
    import shutil
    out = tmp_path / "out"
    shutil.copytree(ref[0], out)
    before = {p.name: p.read_bytes() for p in out.iterdir()}
    # `run` refuses ...
    ref = U.run_job("stereo", out, *SETS, embedded=True, here=True)
    assert ref.returncode == 2 and ref.stderr.count("\n") == 1
    # ... and so does the worker under mpiexec, with the same line, on every rank
    got = worker(2, U.config("stereo"), "--out", str(out), *U.sets(*SETS))
    assert got.returncode == 2, got
    assert got.stderr == ref.stderr, got
    assert got.stdout == ""
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before
    # a bad config: the same one line as `run`, once (not once per rank)
    bad = U.run_job("stereo", tmp_path / "b", *SETS, "system.manna_nodes=0", embedded=True, here=True)
    gotb = worker(2, U.config("stereo"), "--out", str(tmp_path / "b"), *U.sets(*SETS, "system.manna_nodes=0"))
    assert bad.returncode == gotb.returncode == 2
    assert gotb.stderr == bad.stderr and bad.stderr.count("\n") == 1, (bad, gotb)


@pytest.mark.mpi
@needs_mpiexec
def test_worker_with_force_writes_what_run_writes(tmp_path, ref):
    (ref_out, ref), out = ref, tmp_path / "w"
    out.mkdir()
    (out / "stats.json").write_text("{}")        # an earlier run: --force replaces it
    got = worker(2, U.config("stereo"), "--out", str(out), "--force", "--np", "4", *U.sets(*SETS))
    assert got.returncode == 0, got
    # --np does not apply under mpiexec: one warning line saying why
    assert got.stderr == ("mannavisa: warning: --np 4 is ignored: the job's processes are mpiexec's -n (2)\n")
    a, b = U.load_stats(ref_out), U.load_stats(out)
    assert b["processes"] == 2
    assert not U.diff_stats(U.comparable(a), U.comparable(b))
    assert U.read_pngs(ref_out).keys() == U.read_pngs(out).keys()
    for name, img in U.read_pngs(ref_out).items():
        assert (U.read_pngs(out)[name] == img).all(), name
    # the same summary and output line as `run`
    assert got.stdout.splitlines()[-1] == f"-> {out}/  (5 files: config.toml, frame0000-anaglyph.png, ..., stats.json)"
    assert [ln.split()[0] for ln in got.stdout.splitlines()[:-1]] == \
        [ln.split()[0] for ln in ref.stdout.splitlines()[:-1]]


def test_render_and_run_write_one_schema_and_print_the_summary(tmp_path, ref):
    r = U.run_cli(["render", U.config("stereo"), "--out", str(tmp_path / "r"), *U.sets(*SETS)])
    e = ref[1]
    assert r.returncode == 0, r
    sr, se = U.load_stats(tmp_path / "r"), U.load_stats(ref[0])
    assert list(sr) == list(se) == list(TOP_KEYS)
    assert (sr["command"], sr["model"], se["command"], se["model"]) == ("render", "visa", "run", "system")
    assert sr["per_frame"][0].keys() == se["per_frame"][0].keys()
    assert sr["per_frame"][0]["channels"].keys() == se["per_frame"][0]["channels"].keys() == {"left", "right"}
    assert sr["utilization"]["link"] is None and se["utilization"]["link"] > 0
    assert sr["parameter_sets"] == se["parameter_sets"] and sr["pixels_written"] == se["pixels_written"]
    for res, out in ((r, tmp_path / "r"), (e, ref[0])):
        lines = res.stdout.splitlines()
        assert [ln.split()[0] for ln in lines[:3]] == ["frames", "virtual", "wall"]
        assert any(ln.split()[0] == "polygons/s" for ln in lines)
        assert any(ln.split()[0] == "frames/s" for ln in lines)
        assert lines[-1].startswith(f"-> {out}/  (")
