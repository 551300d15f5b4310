"""Hardening, part 5: what a run leaves in --out.

* --out is created if missing (nested paths too);
* an existing run is never silently mixed with a new one: without
  --force the new run refuses (exit 2, one line, the old files untouched
  to the byte); with --force nothing of the old run survives;
* every result file is written atomically: a writer that fails half way
  leaves neither a partial file nor a temporary one (and an older file of
  the same name intact); every file a run leaves in --out came into place
  by a rename from a temporary file (checked with an audit hook loaded
  into every process of the run, MPI ranks included);
* a run interrupted or killed while writing leaves no half-written file.
"""
from __future__ import annotations

import errno
import io
import json
import os
import signal
import subprocess
import time
from contextlib import redirect_stderr, redirect_stdout
from pathlib import Path

import numpy as np
import pytest

import runutil as U

W, H = 48, 40
BASE_TOML = f"[display]\nwidth = {W}\nheight = {H}\n\n[scene]\npolygon_pixels = 30.0\n"


def _main(*argv):
    from mannavisa.cli import main
    err, out = io.StringIO(), io.StringIO()
    with redirect_stderr(err), redirect_stdout(out):
        rc = main(list(argv))
    return rc, err.getvalue()


def _snapshot(d: Path) -> dict:
    return {p.name: (p.read_bytes(), p.stat().st_mtime_ns) for p in sorted(d.iterdir()) if p.is_file()}


def _all_parse(d: Path) -> list[str]:
    return U.unreadable_files(d)


@pytest.fixture
def cfg(tmp_path):
    p = tmp_path / "c.toml"
    p.write_text(BASE_TOML)
    return str(p)


# ------------------------------------------------------------ created, refused, replaced
@pytest.mark.parametrize("cmd", ["render", "run"])
def test_out_is_created_if_missing(tmp_path, cfg, cmd):
    out = tmp_path / "a" / "b" / "c"
    extra = ["--embedded"] if cmd == "run" else []
    rc, err = _main(cmd, cfg, "--out", str(out), *extra)
    assert rc == 0, err
    assert (out / "stats.json").exists() and list(out.glob("*.png"))
    assert _all_parse(out) == []


@pytest.mark.parametrize("cmd", ["render", "run"])
def test_existing_run_is_refused_and_left_untouched(tmp_path, cfg, cmd):
    out = tmp_path / "out"
    extra = ["--embedded"] if cmd == "run" else []
    assert _main(cmd, cfg, "--out", str(out), "--frames", "2", *extra)[0] == 0
    before = _snapshot(out)
    time.sleep(0.01)
    for again in (cmd, "run" if cmd == "render" else "render"):
        ex = ["--embedded"] if again == "run" else []
        rc, err = _main(again, cfg, "--out", str(out), *ex)
        lines = err.strip().splitlines()
        assert rc == 2 and len(lines) == 1, err
        assert str(out) in lines[0] and "--force" in lines[0], lines[0]
    assert _snapshot(out) == before, "the earlier run's files changed"


@pytest.mark.parametrize("leftover", ["stats.json", "frame0007.png", "results.csv", "config.toml"])
def test_any_earlier_result_file_counts_as_a_run(tmp_path, cfg, leftover):
    out = tmp_path / "out"
    out.mkdir()
    (out / leftover).write_bytes(b"from an earlier run")
    rc, err = _main("render", cfg, "--out", str(out))
    assert rc == 2 and leftover in err
    assert (out / leftover).read_bytes() == b"from an earlier run"


def test_force_replaces_every_file_of_the_earlier_run(tmp_path, cfg):
    """Mono run of 3 frames, then a stereo run of 1 frame with --force:
    only the second run's files remain (nothing mixed)."""
    out = tmp_path / "out"
    assert _main("render", cfg, "--out", str(out), "--frames", "3")[0] == 0
    assert {p.name for p in out.iterdir()} == {"frame0000.png", "frame0001.png", "frame0002.png",
                                              "stats.json", "config.toml"}
    (out / "notes.txt").write_text("mine")        # not a result file: kept
    rc, err = _main("run", cfg, "--out", str(out), "--embedded", "--force", "--set", "system.output=stereo")
    assert rc == 0, err
    names = {p.name for p in out.iterdir()}
    assert names == {"frame0000-left.png", "frame0000-right.png", "frame0000-anaglyph.png",
                     "stats.json", "config.toml", "notes.txt"}, names
    assert json.loads((out / "stats.json").read_text())["frames"] == 1
    assert _all_parse(out) == []


def test_force_also_clears_temporaries_of_a_killed_run(tmp_path, cfg):
    out = tmp_path / "out"
    assert _main("render", cfg, "--out", str(out), "--frames", "2")[0] == 0
    (out / ".frame0001.png.k1ll3d.tmp").write_bytes(b"\x89PNG\r\n\x1a\n half")
    assert _main("render", cfg, "--out", str(out), "--force")[0] == 0
    assert _all_parse(out) == [], sorted(p.name for p in out.iterdir())


# ------------------------------------------------------------ atomic writes
class _Full(OSError):
    def __init__(self):
        super().__init__(errno.ENOSPC, "No space left on device (injected)")


@pytest.mark.parametrize("what", ["png", "json", "text"])
@pytest.mark.parametrize("where", ["half-way", "fsync", "rename"])
def test_a_writer_failing_half_way_leaves_nothing(tmp_path, monkeypatch, what, where):
    """The old file stays whole, no new or temporary file appears."""
    from mannavisa import output
    img = np.zeros((4, 5, 3), np.uint8)
    target = tmp_path / {"png": "f.png", "json": "s.json", "text": "c.toml"}[what]
    write = {"png": lambda: output.write_png(target, img + 7),
             "json": lambda: output.write_json(target, {"a": list(range(1000))}),
             "text": lambda: output.write_text(target, "x = 1\n" * 1000)}[what]
    old = {"png": lambda: output.write_png(target, img),
           "json": lambda: output.write_json(target, {"old": True}),
           "text": lambda: output.write_text(target, "old = true\n")}[what]
    old()
    before = target.read_bytes()
    if where == "half-way":
        real_write = io.BufferedWriter.write

        class Half:
            """The file object the writer gets: half the bytes land, then ENOSPC."""

            def __init__(self, f):
                self.f = f

            def write(self, b):
                real_write(self.f, bytes(b)[:max(1, len(b) // 2)])
                raise _Full()

            def __getattr__(self, k):
                return getattr(self.f, k)

            def __enter__(self):
                return self

            def __exit__(self, *exc):
                self.f.close()

        real_fdopen = os.fdopen

        def fdopen(fd, *a, **k):
            return Half(real_fdopen(fd, *a, **k))

        monkeypatch.setattr(output.os, "fdopen", fdopen)
    elif where == "fsync":
        monkeypatch.setattr(output.os, "fsync", lambda fd: (_ for _ in ()).throw(_Full()))
    else:
        monkeypatch.setattr(output.os, "replace", lambda a, b: (_ for _ in ()).throw(_Full()))
    with pytest.raises(OSError):
        write()
    assert sorted(p.name for p in tmp_path.iterdir()) == [target.name], "a partial or temporary file"
    assert target.read_bytes() == before


def test_render_whose_writer_fails_keeps_only_complete_frames(tmp_path, cfg, monkeypatch):
    """The PNG writer dies half way through frame 2's file: frames 0 and 1
    are whole, frame 2 does not exist, nothing temporary is left."""
    from mannavisa import output
    real_bytes = output.png_bytes
    calls = []

    class _HalfWriter:
        def __init__(self, data):
            self.data = data

    def png_bytes(img):
        calls.append(1)
        data = real_bytes(img)
        return _HalfWriter(data) if len(calls) == 3 else data

    real_atomic = output.atomic_write

    def atomic(path, write):
        def w(f):
            write(_Probe(f))
        return real_atomic(path, w)

    class _Probe:
        def __init__(self, f):
            self.f = f

        def write(self, data):
            if isinstance(data, _HalfWriter):
                self.f.write(data.data[: len(data.data) // 2])
                raise _Full()
            return self.f.write(data)

        def __getattr__(self, k):
            return getattr(self.f, k)

    monkeypatch.setattr(output, "png_bytes", png_bytes)
    monkeypatch.setattr(output, "atomic_write", atomic)
    out = tmp_path / "out"
    with pytest.raises(OSError):
        _main("render", cfg, "--out", str(out), "--frames", "4")
    assert sorted(p.name for p in out.iterdir()) == ["frame0000.png", "frame0001.png"]
    assert _all_parse(out) == []


# ------------------------------------------------------------ every file renamed into place
_AUDIT = r"""
import os, sys
_log = os.environ.get("HX_AUDIT_LOG")
if _log:
    _fd = os.open(_log, os.O_WRONLY | os.O_APPEND | os.O_CREAT, 0o600)
    _out = os.environ["HX_AUDIT_OUT"]
    def _hook(event, args):
        if event == "open":
            path, mode, flags = args
            w = (mode is not None and any(c in str(mode) for c in "wax+")) or \
                (mode is None and isinstance(flags, int) and flags & (os.O_WRONLY | os.O_RDWR))
            if w and isinstance(path, (str, bytes, os.PathLike)) and str(os.fsdecode(path)).startswith(_out):
                os.write(_fd, f"open\t{os.fsdecode(path)}\n".encode())
        elif event in ("os.rename", "os.replace"):
            src, dst = args[0], args[1]
            os.write(_fd, f"rename\t{os.fsdecode(src)}\t{os.fsdecode(dst)}\n".encode())
    sys.addaudithook(_hook)
"""


def _audited_run(tmp_path, argv, out: Path):
    site = tmp_path / "site"
    site.mkdir(exist_ok=True)
    (site / "sitecustomize.py").write_text(_AUDIT)
    log = tmp_path / "audit.log"
    env = U.loopback_env(HX_AUDIT_LOG=str(log), HX_AUDIT_OUT=str(out))
    env["PYTHONPATH"] = os.pathsep.join([str(site), *filter(None, [env.get("PYTHONPATH")])])
    r = subprocess.run(U.cli(*argv), env=env, capture_output=True, text=True, timeout=180,
                       stdin=subprocess.DEVNULL)
    assert r.returncode == 0, r.stderr
    opened, renamed = set(), {}
    for line in log.read_text().splitlines():
        kind, *rest = line.split("\t")
        if kind == "open":
            opened.add(os.path.realpath(rest[0]))
        else:
            renamed[os.path.realpath(rest[1])] = os.path.realpath(rest[0])
    not_atomic = []
    for p in sorted(out.iterdir()):
        rp = os.path.realpath(p)
        if rp in opened or rp not in renamed:
            not_atomic.append(p.name)
        elif Path(renamed[rp]).parent != Path(rp).parent:
            not_atomic.append(f"{p.name} (renamed from another directory)")
    return not_atomic


@pytest.mark.parametrize("how", ["embedded", pytest.param("np2", marks=pytest.mark.slow)])
def test_every_file_of_a_run_is_renamed_into_place(tmp_path, cfg, how):
    out = tmp_path / "out"
    extra = ["--embedded"] if how == "embedded" else ["--np", "2"]
    not_atomic = _audited_run(tmp_path, ["run", cfg, "--out", str(out), "--frames", "2", *extra], out)
    assert not_atomic == [], f"written in place (not atomically): {not_atomic}"
    assert len(list(out.glob("*.png"))) == 2


def test_every_file_of_a_render_is_renamed_into_place(tmp_path, cfg):
    out = tmp_path / "out"
    not_atomic = _audited_run(tmp_path, ["render", cfg, "--out", str(out), "--frames", "2"], out)
    assert not_atomic == [], f"written in place (not atomically): {not_atomic}"


# ------------------------------------------------------------ interrupted while writing
_SLOW_FSYNC = r"""
import os, time
if os.environ.get("PMI_RANK", "0") == "0" and os.environ.get("HX_SLOW_FSYNC"):
    _real = os.fsync
    def fsync(fd):
        try:
            name = os.readlink(f"/proc/self/fd/{fd}")
        except OSError:
            name = ""
        if name.endswith(".tmp") and "frame0001" in name:
            time.sleep(float(os.environ["HX_SLOW_FSYNC"]))     # caught in the middle of a write
        return _real(fd)
    os.fsync = fsync
"""


#: frames of the interrupted run: far more than it reaches, so a process
#: that outlived its launcher would still be rendering long after
#: ORPHAN_WAIT_S (a run that ended by itself would hide it)
INTERRUPTED_FRAMES = 2000
#: how long the job's processes get to end after the launcher returned
#: (or was killed): generous, so a loaded machine passes; what it guards
#: against runs on for the whole INTERRUPTED_FRAMES
ORPHAN_WAIT_S = 20.0


def _interrupt_mid_write(tmp_path, sig, extra, frames=INTERRUPTED_FRAMES):
    site = tmp_path / "site"
    site.mkdir(exist_ok=True)
    (site / "sitecustomize.py").write_text(_SLOW_FSYNC)
    env = U.loopback_env(HX_SLOW_FSYNC="2")
    env["PYTHONPATH"] = os.pathsep.join([str(site), *filter(None, [env.get("PYTHONPATH")])])
    out = tmp_path / "out"
    args = U.cli("run", U.config("stereo"), "--out", str(out), "--frames", str(frames), *U.sets(*U.SMALL), *extra)
    proc = subprocess.Popen(args, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            stdin=subprocess.DEVNULL, start_new_session=True)
    t0 = time.monotonic()
    while time.monotonic() - t0 < 60 and proc.poll() is None:
        if out.exists() and any(p.name.endswith(".tmp") for p in out.iterdir()):
            break
        time.sleep(0.02)
    assert proc.poll() is None, "the run ended before the slow write"
    os.kill(proc.pid, sig)
    try:
        proc.communicate(timeout=30)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.communicate()
    # every process of the job ends (formerly: 2.5 s of sleep, then a look,
    # which a loaded machine failed); then the files are judged, no write
    # being in progress any more
    left = U.wait_no_workers(timeout=ORPHAN_WAIT_S, marker=str(out))
    for pid, _ in left:
        os.kill(pid, signal.SIGKILL)
    return proc.returncode, _all_parse(out), left


@pytest.mark.slow      # the default run: the launcher SIGTERMed mid-write (the same handler as Ctrl-C), below
def test_interrupted_embedded_run_leaves_no_partial_file(tmp_path):
    rc, bad, left = _interrupt_mid_write(tmp_path, signal.SIGINT, ["--embedded"])
    assert rc == 130 and bad == [] and left == []


@pytest.mark.slow      # the default run: the launcher SIGTERMed mid-write (the same handler as Ctrl-C), below
@pytest.mark.mpi
def test_interrupted_distributed_run_leaves_no_partial_file(tmp_path):
    rc, bad, left = _interrupt_mid_write(tmp_path, signal.SIGINT, ["--np", "3"])
    assert left == []
    assert rc == 130 and bad == [], bad


@pytest.mark.mpi
@pytest.mark.parametrize("sig", ["SIGTERM", pytest.param("SIGKILL", marks=pytest.mark.slow)])
def test_launcher_terminated_mid_write_leaves_no_partial_file(tmp_path, sig):
    """SIGTERM (timeout, systemd, scancel) or SIGKILL of `mannavisa run`
    while a rank is in the middle of writing an image."""
    rc, bad, left = _interrupt_mid_write(tmp_path, getattr(signal, sig), ["--np", "3"])
    assert left == []
    assert rc != 0 and bad == [], (rc, bad)
