"""The distributed emulation is deterministic: the same config gives the
same image bytes and the same virtual-time figures

* for `mannavisa run --embedded` and for MPI runs on 1, 2, 3 (and 4) OS
  processes (MANNA nodes and VISA channels land on different ranks),
* from one run to the next,
* through the in-process API, and through one run body executed on several
  MPI communicators (world, a dup, a split, self), as mpi4py's own tests do.

Only wall_time_s and processes may differ (runutil.VOLATILE).
"""
from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

import runutil as U

FRAMES = 2
# small display, the paper's 8 MANNA nodes, a spinning object so that the
# second frame differs from the first (and reflectance maps are re-sent)
OVERRIDES = (*U.SMALL, "system.manna_nodes=8", "scene.spin_deg_per_frame=5")
EXPECTED_FILES = {
    "mono": ["frame0000-mono.png", "frame0001-mono.png"],
    "stereo": [f"frame{f:04d}-{c}.png" for f in range(FRAMES) for c in ("anaglyph", "left", "right")],
}
MPI_CASES = [("mono", 1), ("mono", 2), ("mono", 3),
             ("stereo", 1), ("stereo", 2), ("stereo", 3), ("stereo", 4)]
#: the default run keeps the demo's 3 ranks for stereo (a VISA on each of
#: ranks 1 and 2); the others run with -m slow (CI):
#: 1..3 ranks of the same stereo body are also held to the in-process run
#: by test_same_on_every_communicator (COMM_SELF, the 2 + 1 split, WORLD)
DEFAULT_MPI_CASES = {("stereo", 3)}

needs_mpiexec = pytest.mark.skipif(not U.mpiexec().exists(),
                                   reason="no mpiexec next to the Python interpreter")


class Runs:
    """Each distinct run is done once per module and shared by the tests."""

    def __init__(self, factory):
        self.factory = factory
        self.cache = {}

    def get(self, mode: str, how: str, rep: int = 0):
        key = (mode, how, rep)
        if key not in self.cache:
            out = self.factory.mktemp(f"{mode}-{how}-{rep}")
            kw = {"embedded": True} if how == "embedded" else {"np_": int(how[2:])}
            res = U.run_job(mode, out, *OVERRIDES, frames=FRAMES, timeout=150, **kw)
            assert res.returncode == 0, res
            assert U.leftovers(out) == []
            self.cache[key] = (U.load_stats(out), U.read_pngs(out), res)
        return self.cache[key]


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    return Runs(tmp_path_factory)


def assert_same(a, b, what: str):
    (sa, ia, _), (sb, ib, _) = a, b
    assert sorted(ia) == sorted(ib), f"{what}: different PNG files"
    for name in ia:
        assert ia[name].shape == ib[name].shape, f"{what}: {name} shape"
        if not np.array_equal(ia[name], ib[name]):
            n = int((ia[name] != ib[name]).any(axis=-1).sum())
            pytest.fail(f"{what}: {name} differs in {n} pixel(s)")
    diffs = U.diff_stats(U.comparable(sa), U.comparable(sb))
    assert not diffs, f"{what}: stats differ:\n" + "\n".join(diffs)


# ----------------------------------------------------------------- embedded
@pytest.mark.parametrize("mode", ["mono", "stereo"])
def test_embedded_outputs(runs, mode):
    stats, imgs, res = runs.get(mode, "embedded")
    assert sorted(imgs) == EXPECTED_FILES[mode]
    assert stats["processes"] == 1 and stats["frames"] == FRAMES
    assert isinstance(stats["virtual_time_s"], list) and len(stats["virtual_time_s"]) == FRAMES
    assert len(stats["per_frame"]) == FRAMES
    assert stats["parameter_sets"] > 0 and stats["polygons_per_s"] > 0
    # the object spins: the second frame is a different picture, and
    # something other than the background was drawn
    ch = "mono" if mode == "mono" else "left"
    a, b = imgs[f"frame0000-{ch}.png"], imgs[f"frame0001-{ch}.png"]
    assert a.any() and not np.array_equal(a, b)
    if mode == "stereo":
        assert not np.array_equal(imgs["frame0000-left.png"], imgs["frame0000-right.png"])


@pytest.mark.parametrize("mode", ["mono", "stereo"])
def test_embedded_repeat_identical(runs, mode):
    assert_same(runs.get(mode, "embedded"), runs.get(mode, "embedded", rep=1),
                f"{mode}: embedded run vs its repeat")


# ---------------------------------------------------------------------- MPI
@pytest.mark.mpi
@needs_mpiexec
@pytest.mark.parametrize("mode,np_", [pytest.param(m, n, id=f"{m}-np{n}",
                                                  marks=() if (m, n) in DEFAULT_MPI_CASES else pytest.mark.slow)
                                     for m, n in MPI_CASES])
def test_mpi_matches_embedded(runs, mode, np_):
    ref = runs.get(mode, "embedded")
    got = runs.get(mode, f"np{np_}")
    assert got[0]["processes"] == np_
    assert_same(ref, got, f"{mode}: --embedded vs --np {np_}")


@pytest.mark.slow      # the default run: test_mpi_matches_embedded (each MPI run equals the one reference)
@pytest.mark.mpi
@needs_mpiexec
@pytest.mark.parametrize("mode,np_", [("stereo", 3)])
def test_mpi_repeat_identical(runs, mode, np_):
    assert_same(runs.get(mode, f"np{np_}"), runs.get(mode, f"np{np_}", rep=1),
                f"{mode}: --np {np_} vs its repeat")


# ------------------------------------------------------------ in-process API
def _api(mode, out):
    from mannavisa.config import load_config
    from mannavisa.system.run import run
    from network.host.transport import InprocTransport
    cfg = load_config(U.config(mode), list(OVERRIDES))
    stats, r = run(cfg, InprocTransport(), frames=FRAMES, out_dir=out)
    return json.loads(json.dumps(stats)), U.read_pngs(out), r


@pytest.mark.parametrize("mode", ["mono", "stereo"])
def test_inprocess_api_twice_identical(runs, tmp_path, mode):
    a = _api(mode, tmp_path / "a")
    b = _api(mode, tmp_path / "b")
    assert_same(a, b, f"{mode}: run(cfg, InprocTransport()) twice")
    # and the same as the CLI's --embedded run in another process, once the
    # API's stats get what the CLI adds to every stats.json (mannavisa.stats)
    from mannavisa.stats import RUN, complete
    from mannavisa.system.frames import frame_warnings
    r = a[2]
    full = complete(a[0], RUN, r.cfg, r.mesh, r.names, U.config(mode), OVERRIDES,
                    warnings=frame_warnings(r.scene, a[0]["per_frame"]))
    assert_same((json.loads(json.dumps(full)), a[1], r), runs.get(mode, "embedded"),
                f"{mode}: API vs mannavisa run --embedded")
    # the Run object's last images are what was written
    for name, im in r.images.items():
        assert np.array_equal(im, a[1][f"frame{FRAMES - 1:04d}-{name}.png"])


# ------------------------------------------- one body, several communicators
@pytest.mark.mpi
@needs_mpiexec
@pytest.mark.parametrize("mode", ["stereo"])
def test_same_on_every_communicator(tmp_path, mode):
    """`run` on COMM_WORLD (3 ranks), a Dup of it, the two halves of a Split
    (2 ranks and 1 rank) and COMM_SELF on every rank: all give the digest of
    the in-process run."""
    ref_out = tmp_path / "ref"
    ref_stats, _, _ = _api(mode, ref_out)
    ref = (U.digest_stats(ref_stats), U.digest_images(ref_out))
    cmd = [str(U.mpiexec()), "-n", "3", sys.executable, str(U.ROOT / "tests" / "runutil.py"),
           "comms", str(tmp_path / "comms"), str(FRAMES), U.config(mode),
           *[s for s in OVERRIDES]]
    p = subprocess.run(cmd, capture_output=True, text=True, timeout=150, env=U.loopback_env(),
                       cwd=U.ROOT, stdin=subprocess.DEVNULL)
    assert p.returncode == 0, f"rc={p.returncode}\nstdout:\n{p.stdout}\nstderr:\n{p.stderr}"
    rows = [ln.split() for ln in p.stdout.splitlines() if ln.startswith("DIGEST ")]
    got = {r[1]: (int(r[2]), r[3], r[4]) for r in rows}
    assert set(got) == {"world", "dup", "split0", "split1", "self0", "self1", "self2"}, p.stdout
    sizes = {k: v[0] for k, v in got.items()}
    assert sizes == {"world": 3, "dup": 3, "split0": 2, "split1": 1,
                     "self0": 1, "self1": 1, "self2": 1}
    for label, (_, s, i) in sorted(got.items()):
        assert (s, i) == ref, f"communicator {label}: stats/images differ from the in-process run"
