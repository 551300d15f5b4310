"""A first run compiles on both cores (issue 23): one compile lock per
kernel, so two processes compile different kernels side by side and the
same kernel once; the launcher's and --embedded's compile helper (a forked
child on MANNA's numpy reference) compiles the network and VISA kernels
while the command compiles MANNA's, dies with it, and leaves nothing."""
from __future__ import annotations

import fcntl
import os
import subprocess
import sys
import time

import pytest

import runutil as U
from mannavisa import progress
from mannavisa.config import load_config
from mannavisa.launch import compile_helper


def _try_lock(key: str) -> bool:
    """Could another process take `key`'s compile lock now?"""
    fd = os.open(progress._lock_path(key), os.O_RDWR | os.O_CREAT, 0o600)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        fcntl.flock(fd, fcntl.LOCK_UN)
        return True
    except BlockingIOError:
        return False
    finally:
        os.close(fd)


def _hold_in_child(key: str):
    """A child holding `key`'s lock until it reads a byte; (pid, write end)."""
    r1, w1 = os.pipe()          # child -> parent: holding
    r2, w2 = os.pipe()          # parent -> child: release
    pid = os.fork()
    if pid == 0:
        try:
            with progress.compile_lock(key):
                os.write(w1, b"h")
                os.read(r2, 1)
        finally:
            os._exit(0)
    assert os.read(r1, 1) == b"h"
    return pid, w2


def test_one_lock_per_kernel():
    pid, release = _hold_in_child("test.kernel_a")
    try:
        assert not _try_lock("test.kernel_a")     # the same kernel waits
        assert _try_lock("test.kernel_b")         # another compiles meanwhile
    finally:
        os.write(release, b"r")
        os.waitpid(pid, 0)
    assert _try_lock("test.kernel_a")


def test_lock_is_reentrant_and_nests_across_kernels():
    with progress.compile_lock("test.outer"):
        with progress.compile_lock("test.outer"):         # a kernel's own compile again
            with progress.compile_lock("test.inner"):     # its callee's
                held = progress._HELD.keys
                assert (held["test.outer"], held["test.inner"]) == (2, 1)
        assert progress._HELD.keys["test.inner"] == 0
    assert _try_lock("test.outer") and _try_lock("test.inner")


@pytest.mark.parametrize("counting", [True, False])
def test_waits_count_as_compile_only_while_a_helper_runs(counting):
    progress.announce_compiles()
    pid, release = _hold_in_child("test.kernel_w")
    before = progress.compile_seconds()
    progress.count_lock_waits(counting)
    try:
        os.write(release, b"r")         # the child lets go while we wait
        with progress.compile_lock("test.kernel_w"):
            pass
    finally:
        progress.count_lock_waits(False)
        os.waitpid(pid, 0)
    grew = progress.compile_seconds() - before
    assert (grew > 0) if counting else (grew == 0), grew


HELPER = """
import os, sys, time
from mannavisa.config import load_config
from mannavisa.launch import compile_helper
cfg = load_config(sys.argv[1], ["display.width=160", "display.height=128"])
print(compile_helper(cfg), flush=True)
time.sleep(3600)
"""


def _gone(pid: int) -> bool:
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().rsplit(")", 1)[1].split()[0] in ("Z", "X")
    except OSError:
        return True


def test_helper_dies_with_its_command(tmp_path):
    """SIGKILL the command while its helper compiles (a fresh numba cache):
    the helper ends too, before it has compiled the span kernel (a helper
    that outlived the command would compile on and save it)."""
    cache = tmp_path / "cache"
    env = U.loopback_env(NUMBA_CACHE_DIR=str(cache))
    p = subprocess.Popen([sys.executable, "-c", HELPER, U.config("mono")], stdout=subprocess.PIPE,
                         text=True, env=env)
    try:
        child = int(p.stdout.readline())
        assert child > 0 and not _gone(child)
    finally:
        p.kill()
        p.wait()
    while not _gone(child):             # the test's time limit bounds this
        time.sleep(0.05)
    assert not list(cache.rglob("kernel.render_batch-*.nbc"))


def test_no_helper_once_compiled(tmp_path):
    """A machine that compiled this kind of config forks nothing."""
    r = U.run_job("mono", tmp_path / "a", *U.SMALL, extra=["--embedded"], timeout=900)
    assert r.returncode == 0, r
    cfg = load_config(U.config("mono"), list(U.SMALL))
    assert progress.kernels_stamp(cfg).exists()
    assert compile_helper(cfg) == 0


@pytest.mark.slow
def test_first_embedded_run_compiles_each_kernel_once_on_two_processes(tmp_path):
    """A fresh numba cache: the command itself compiles MANNA's kernels and
    the helper the network's and VISA's (numba's cache log of the command
    names only MANNA's), each kernel once; the images equal a warm run's."""
    cache = tmp_path / "cache"
    env = U.loopback_env(NUMBA_CACHE_DIR=str(cache), NUMBA_DEBUG_CACHE="1")
    r = subprocess.run([sys.executable, "-m", "mannavisa.cli", "run", U.config("stereo"), "--out",
                        str(tmp_path / "cold"), "--embedded", *U.sets(*U.SMALL)], env=env,
                       capture_output=True, text=True, timeout=900)
    assert r.returncode == 0, r.stderr
    saved = {ln.split("/")[-1].split("-")[0] for ln in r.stdout.splitlines() if "data saved to" in ln}
    assert saved and all(k.split(".")[0] in ("setup", "transform", "cull") for k in saved), saved
    index = sorted(p.name.split("-")[0] for p in cache.rglob("*.nbi"))
    assert "kernel.render_batch" in index and "arbiter._round_robin_kernel" in index, index
    assert len(index) == len(set(index)), index
    assert len(list(cache.rglob("kernel.render_batch-*.nbc"))) == 1
    warm = U.run_job("stereo", tmp_path / "warm", *U.SMALL, extra=["--embedded"], timeout=900)
    assert warm.returncode == 0, warm
    for name in ("frame0000-left.png", "frame0000-right.png", "frame0000-anaglyph.png"):
        assert (tmp_path / "cold" / name).read_bytes() == (tmp_path / "warm" / name).read_bytes(), name
