"""A failing rank ends the whole job quickly and cleanly.

Fault injection (mannavisa/system/run.py): MANNAVISA_FAULT=raise@RANK@FRAME makes
that rank raise at the start of that frame, kill@RANK@FRAME makes it
SIGKILL itself.  For every case: the job ends within 10 s of the fault (the
rank writes the moment to MANNAVISA_FAULT_STAMP: start-up, which a loaded
machine stretches, is not counted), exits non-zero,
stderr is exactly one line naming the rank and the cause (no traceback, no
MPI noise), no worker process survives, and --out holds no half-written
file (every PNG decodes, no *.tmp, frames are complete sets).

A bad config never starts a process: exit 2 and one line naming the key.
"""
from __future__ import annotations

import json
import re
import time

import pytest

import runutil as U

# stereo on 3 ranks: rank 0 = network model + some MANNA nodes, ranks 1 and
# 2 = one VISA each + MANNA nodes
NP = 3
OVERRIDES = (*U.SMALL, "system.manna_nodes=8")
FRAMES = 2
CHANNEL_FILES = ("anaglyph", "left", "right")
LIMIT_S = 10.0              # from the fault to the end of the job

FAULTS = [
    ("raise@1@0", r"^mannavisa: error: rank 1: RuntimeError: injected fault at frame 0$"),
    ("raise@0@1", r"^mannavisa: error: rank 0: RuntimeError: injected fault at frame 1$"),
    ("kill@2@0", r"^mannavisa: error: rank 2 \(pid \d+\) killed\b.*$"),
    ("kill@1@1", r"^mannavisa: error: rank 1 \(pid \d+\) killed\b.*$"),
]

needs_mpiexec = pytest.mark.skipif(not U.mpiexec().exists(),
                                   reason="no mpiexec next to the Python interpreter")


def _check_outputs(out):
    assert out.is_dir()
    assert U.leftovers(out) == [], "half-written (temporary) files left in --out"
    imgs = U.read_pngs(out)            # raises if any PNG does not decode
    frames = {}
    for name in imgs:
        m = re.fullmatch(r"frame(\d{4})-(\w+)\.png", name)
        assert m, f"unexpected file {name}"
        frames.setdefault(int(m.group(1)), set()).add(m.group(2))
    for f, chans in frames.items():
        assert chans == set(CHANNEL_FILES), f"frame {f}: incomplete set of images {sorted(chans)}"
    if (out / "stats.json").exists():
        json.loads((out / "stats.json").read_text())
    return frames


#: the default run: an error on a VISA rank at frame 0 (test_fault_injection
#: kills ranks); rank 0's error and the kills are slow
SLOW_FAULTS = {"raise@0@1", "kill@1@1", "kill@2@0"}


@pytest.mark.mpi
@needs_mpiexec
@pytest.mark.parametrize("fault,line", [pytest.param(f, ln, marks=pytest.mark.slow if f in SLOW_FAULTS else (),
                                                     id=f) for f, ln in FAULTS])
def test_failing_rank_ends_job(tmp_path, fault, line):
    out = tmp_path / "out"
    stamp = tmp_path / "fault-time"
    res = U.run_job("stereo", out, *OVERRIDES, np_=NP, frames=FRAMES, timeout=120,
                    env=U.loopback_env(MANNAVISA_FAULT=fault, MANNAVISA_FAULT_STAMP=stamp))
    ended = time.time()
    assert stamp.exists(), f"the fault never struck: {res}"
    wall = ended - float(stamp.read_text())
    print(f"{fault}: exit {res.returncode} {wall:.2f} s after the fault; stderr {res.stderr!r}")
    left = U.wait_no_workers(timeout=1.0, marker=str(out))
    assert not left, f"processes left behind: {left}"
    assert wall < LIMIT_S, f"job took {wall:.1f} s after the fault to end (limit {LIMIT_S} s)"
    assert res.returncode != 0
    assert "Traceback" not in res.stderr
    lines = [ln for ln in res.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1, f"expected one stderr line, got {len(lines)}:\n{res.stderr}"
    assert re.match(line, lines[0]), f"stderr line {lines[0]!r} does not match {line!r}"
    frames = _check_outputs(out)
    # nothing of the failing frame or later (earlier frames may or may not
    # have been written by rank 0 before the job was ended)
    fault_frame = int(fault.rsplit("@", 1)[1])
    assert all(f < fault_frame for f in frames), f"images of frame(s) {sorted(frames)} written"
    assert not (out / "stats.json").exists()


@pytest.mark.mpi
@needs_mpiexec
def test_no_fault_no_noise(tmp_path):
    """Control: the same job without a fault succeeds with an empty stderr."""
    out = tmp_path / "out"
    res = U.run_job("stereo", out, *OVERRIDES, np_=NP, frames=1, timeout=60)
    assert res.returncode == 0, res
    assert res.stderr.strip() == ""
    assert _check_outputs(out) == {0: set(CHANNEL_FILES)}
    assert not U.wait_no_workers(timeout=1.0, marker=str(out))


@pytest.mark.mpi
@needs_mpiexec
def test_bad_mesh_ends_job_with_its_line(tmp_path):
    """A mesh that does not load (found by the ranks, after the launch):
    one stderr line, a rank and the mesh's error as the CLI prints it."""
    mesh, line = U.bad_ply(tmp_path / "bad.ply")
    out = tmp_path / "out"
    # a config of its own: the shipped ones set scene.polygon_pixels, and a
    # mesh file on top of them earns a (correct) note line before the error
    cfg = tmp_path / "plain.toml"
    cfg.write_text("[system]\nmanna_nodes = 2\n[camera]\neye = [0.0, 0.0, 3.0]\n")   # fit off: the ranks read it
    res = U.run_job(str(cfg), out, *U.SMALL, f"scene.mesh={mesh}", np_=2, timeout=60)
    assert res.returncode != 0
    assert "Traceback" not in res.stderr
    lines = [ln for ln in res.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1, f"expected one stderr line, got {len(lines)}:\n{res.stderr}"
    assert re.fullmatch(r"mannavisa: error: rank \d+: " + re.escape(line), lines[0]), lines[0]
    assert not U.wait_no_workers(timeout=1.0, marker=str(out))


# --------------------------------------------------------------- bad config
def _bad_file(tmp_path):
    p = tmp_path / "bad.toml"
    p.write_text((U.CONFIGS / "mono.toml").read_text().replace(
        "manna_nodes = 8", "manna_nodes = 8\nlink_bandwith = 5e7"))
    return str(p)


BAD = [
    ("value", lambda tp: (U.config("mono"), ["system.link_bandwidth=-5"]), "system.link_bandwidth"),
    ("type", lambda tp: (U.config("mono"), ["system.manna_nodes=eight"]), "system.manna_nodes"),
    ("unknown-key", lambda tp: (_bad_file(tp), []), "system.link_bandwith"),
]


# --embedded and --np 2 check the config in the same place, before they part:
# the default run tries the launcher (np2), the embedded ones are slow
@pytest.mark.parametrize("how", [pytest.param("embedded", marks=pytest.mark.slow), "np2"])
@pytest.mark.parametrize("case,make,key", BAD, ids=[b[0] for b in BAD])
def test_bad_config_exit_2(tmp_path, how, case, make, key):
    cfg, overrides = make(tmp_path)
    out = tmp_path / "out"
    kw = {"embedded": True} if how == "embedded" else {"np_": 2}
    res = U.run_job(cfg, out, *overrides, timeout=60, **kw)
    assert res.returncode == 2, res
    assert "Traceback" not in res.stderr and "Traceback" not in res.stdout
    lines = [ln for ln in res.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1, res
    assert lines[0].startswith("mannavisa: error: ") and key in lines[0], lines[0]
    # found before any process started (not by a rank, which names itself;
    # formerly a wall-clock bound, which a loaded machine broke)
    assert not re.match(r"mannavisa: error: rank \d+", lines[0]), lines[0]
    assert not out.exists(), "--out created although the config was rejected"
    assert not U.worker_processes(marker=str(out))
