"""What a run tells a person at a terminal: the progress bar of a long run
(frames done, virtual time, wall/virtual), drawn by the launcher for a
multi-process job, nothing when stderr is not a terminal; and the notice,
once, that numba is compiling the kernels (only when it is)."""
from __future__ import annotations

import io
import re
import sys

import pytest
from numba import njit
from numba.core import event

import runutil as U
from mannavisa import progress

needs_mpiexec = pytest.mark.skipif(not U.mpiexec().exists(), reason="bundled mpiexec not installed")
LONG = 5                       # frames: more than a few
# one bar draw: nothing in it crosses into the next draw (a first draw
# without the virtual-time postfix must not borrow the next one's)
BAR = re.compile(r"run: +\d+%\|[^|\r]*\| (\d+)/(\d+) \[[^\]\r]*?, virtual (\d+\.\d+) ms, wall/virtual (\d+\.\d+|-)\]")


def _bars(text: str) -> list[tuple[int, int, float]]:
    return [(int(m[1]), int(m[2]), float(m[3])) for m in BAR.finditer(text)]


@pytest.mark.parametrize("how", ["embedded", pytest.param(2, marks=[pytest.mark.mpi, needs_mpiexec])])
def test_progress_bar_on_a_terminal(tmp_path, how):
    out = tmp_path / "o"
    args = ["run", U.config("mono"), "--out", str(out), "--frames", str(LONG), *U.sets(*U.SMALL)]
    args += ["--embedded"] if how == "embedded" else ["--np", str(how)]
    rc, text = U.run_pty(args)
    assert rc == 0, text
    bars = _bars(text)
    assert bars and bars[-1][:2] == (LONG, LONG), text
    st = U.load_stats(out)
    # the bar's virtual time after the last frame is the run's
    assert f"{bars[-1][2]:.3f}" == f"{sum(st['virtual_time_s']) * 1e3:.3f}"
    done = [b[0] for b in bars]
    assert done == sorted(done) and set(done) <= set(range(LONG + 1))
    assert re.search(r"(^|\r) +frames +5\r?$", text, re.M), text     # the table follows the bar


@pytest.mark.parametrize("how", ["embedded", pytest.param(2, marks=[pytest.mark.mpi, needs_mpiexec, pytest.mark.slow])])
def test_no_bar_when_not_a_terminal(tmp_path, how):
    extra = ["--embedded"] if how == "embedded" else ["--np", str(how)]
    r = U.run_job("mono", tmp_path / "o", *U.SMALL, frames=LONG, extra=extra)
    assert r.returncode == 0, r
    assert r.stderr == "" and "run:" not in r.stdout and "\r" not in r.stdout, r


def test_no_bar_for_a_few_frames(tmp_path):
    rc, text = U.run_pty(["run", U.config("mono"), "--out", str(tmp_path / "o"), "--frames",
                          str(progress.FEW_FRAMES), "--embedded", *U.sets(*U.SMALL)])
    assert rc == 0 and not _bars(text) and re.search(r"(^|\r) +frames +3\r?$", text, re.M), text


class _Tty(io.StringIO):
    def __init__(self, tty: bool):
        super().__init__()
        self.tty = tty

    def isatty(self):
        return self.tty


def _fresh_kernel():
    """A function numba has never compiled (no cache): calling it compiles."""
    @njit(cache=False)
    def k(x):
        return x * 2 + 1
    return k


@pytest.mark.parametrize("tty", [True, False])
def test_compile_notice_once_on_a_terminal(tty, monkeypatch):
    monkeypatch.delenv(progress.TERMINAL_ENV, raising=False)
    stream = _Tty(tty)
    n = progress._CompileNotice(stream)
    event.register("numba:compile", n)
    try:
        _fresh_kernel()(1)
        _fresh_kernel()(2.5)
    finally:
        event.unregister("numba:compile", n)
    n.finish()
    text = stream.getvalue()
    if tty:
        # the notice once, the seconds counted on in place after it
        # (backspaces), the total at the end
        assert text.count(progress.NOTICE) == 1, text
        m = re.fullmatch(re.escape(progress.NOTICE) + r": [\x08 0-9.s]*?(\d+\.\d) s *\x08*\n", text)
        assert m and n.seconds() > 0 and abs(float(m.group(1)) - n.seconds()) < 0.06, text
    else:
        assert text == ""


def test_no_compile_notice_from_a_cached_run(tmp_path):
    """The second run of a command loads every kernel from numba's cache and
    says nothing (the first says so at most once, if the cache was cold)."""
    texts = []
    for i in range(2):
        rc, text = U.run_pty(["render", U.config("mono"), "--out", str(tmp_path / str(i)), *U.sets(*U.SMALL)])
        assert rc == 0, text
        texts.append(text)
    assert texts[0].count(progress.NOTICE) <= 1
    assert progress.NOTICE not in texts[1], texts[1]


@pytest.mark.slow
@needs_mpiexec
def test_compile_notice_on_a_fresh_cache(tmp_path):
    """With an empty numba cache: the notice once (two ranks compile, the
    launcher shows it once), and only the kernels the command calls are
    compiled (render runs no network model and no MANNA node batching)."""
    cache = tmp_path / "numba-cache"
    env = U.loopback_env(NUMBA_CACHE_DIR=str(cache))
    rc, text = U.run_pty(["render", U.config("mono"), "--out", str(tmp_path / "r"), *U.sets(*U.SMALL)],
                         env=env, timeout=900)
    assert rc == 0 and text.count(progress.NOTICE) == 1, text
    index = {p.name.split("-")[0] for p in cache.rglob("*.nbi")}
    assert "kernel.render_batch" in index and "transform.vertex_kernel" in index, index
    assert "arbiter._round_robin_kernel" not in index and "node._batch_chain" not in index, index
    env = U.loopback_env(NUMBA_CACHE_DIR=str(tmp_path / "numba-cache-2"))
    rc, text = U.run_pty(["run", U.config("mono"), "--out", str(tmp_path / "n"), "--np", "2",
                          *U.sets(*U.SMALL)], env=env, timeout=900)
    assert rc == 0 and text.count(progress.NOTICE) == 1, text
    # the parameter-set unpack: one signature for the wire's read-only bytes and writable arrays
    assert len(list((tmp_path / "numba-cache-2").rglob("paramset.unpack_records-*.nbc"))) == 1
