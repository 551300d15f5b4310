"""Starting and watching a multi-process run.

`mannavisa run` (not already under an MPI launcher) starts the bundled
mpiexec with N copies of `python -m mannavisa.worker`, and watches them:
each rank records its pid; a rank that raises writes one line of cause,
prints it and calls MPI_Abort; a rank that dies without a word (killed)
is noticed by the watchdog, which ends the whole job within seconds.
Either way the launcher prints one line naming the rank and the cause and
exits non-zero; the job's process group is killed so nothing is left.
"""
from __future__ import annotations

import ctypes
import os
import re
import select
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

from tqdm import tqdm

from manna import pipeline
from network.host.transport import InprocTransport

from .errors import UserError
from .output import abandon_writes
from .progress import (COMPILED_ENV, NOTICE, START_ENV, TERMINAL_ENV, compile_finished, compile_lock,
                       compile_seconds, count_lock_waits, kernels_stamp, notice_said, process_start,
                       quiet_compiles, terminal)
from .rundir import CHECKPOINTS
from .system.run import run

MPI_ENV = ("PMI_RANK", "PMI_SIZE", "PMIX_RANK", "OMPI_COMM_WORLD_SIZE", "SLURM_PROCID", "MPI_LOCALRANKID")
STATUS_ENV = "MANNAVISA_STATUS_DIR"
GRACE_S = 3.0


# what the rank's shell prints when Python ends by a signal (the launcher
# names the rank and signal itself)
_SHELL_REPORT = re.compile(r"^(\S*sh: \d+: )?(Killed|Terminated|Aborted|Segmentation fault|Bus error|"
                           r"Hangup|Quit|Illegal instruction|Floating point exception|User defined signal \d)"
                           r"( \(core dumped\))?\s*$")


def under_mpi() -> bool:
    return any(k in os.environ for k in MPI_ENV)


def find_mpiexec() -> str:
    cand = Path(sys.executable).parent / "mpiexec"
    if cand.exists():
        return str(cand)
    w = shutil.which("mpiexec")
    if not w:
        raise UserError("mpiexec not found: install the 'mpich' wheel (pip install mpich) or use --embedded")
    return w


def _alive(pid: int) -> bool:
    try:
        with open(f"/proc/{pid}/stat") as f:
            state = f.read().rsplit(")", 1)[1].split()[0]
        return state not in ("Z", "X")
    except (OSError, IndexError):
        return False


def precompile(cfg: dict) -> float:
    """Before a distributed run's ranks start: compile, in this process,
    every kernel the run's first frame calls (the config's own first
    frame, rendered in-process and thrown away), so that the ranks only
    load them from the cache; on both cores (compile_helper).  Skipped
    (0 s) when this machine already did so for these sources and this
    kind of config (progress.kernels_stamp); returns the seconds spent
    compiling.  Whatever the ranks still miss they compile under
    compile_lock, once."""
    stamp = kernels_stamp(cfg)
    if stamp.exists():
        return 0.0
    before = compile_seconds()
    # the frame is only a vehicle for the compiles: no injected fault
    # (tests) strikes it, and an error in it (a mesh that does not load)
    # is left to the ranks, which report it as a run's error
    hidden = {k: os.environ.pop(k) for k in FAULT_ENV if k in os.environ}
    try:
        with compile_lock("precompile"):
            if not stamp.exists():          # another launcher did it meanwhile
                helper, done = compile_helper(cfg), False
                try:
                    run(cfg, InprocTransport(), frames=1, out_dir=None)
                    done = True
                finally:
                    end_compile_helper(helper, cfg if done else None)
    except Exception:                   # noqa: BLE001 - see above
        pass
    finally:
        os.environ.update(hidden)
    compile_finished()
    # numba's compiles, and the waits for the helper's: loading kernels and
    # the thrown-away frame are start-up (the summary's remainder)
    return compile_seconds() - before


FAULT_ENV = ("MANNAVISA_FAULT", "MANNAVISA_FAULT_STAMP")


def compile_helper(cfg: dict) -> int:
    """A first run's second core: fork a child that renders the config's
    first frame with MANNA's plain numpy reference (manna.pipeline.FAST
    off), so it reaches the network and VISA kernels at once and compiles
    them while this process compiles MANNA's; each kernel's lock
    (progress.compile_lock) makes the later of the two load what the
    other compiled.  The child only compiles: its frame is thrown away,
    nothing it does is seen, it dies with this process, and whatever it
    fails at this process compiles itself.  Forks only when this machine
    has not compiled this kind of config (kernels_stamp) and this process
    has one thread; returns the child's pid (0: none)."""
    if kernels_stamp(cfg).exists() or threading.active_count() > 1 or not hasattr(os, "fork"):
        return 0
    sys.stdout.flush()
    sys.stderr.flush()
    parent = os.getpid()
    pid = os.fork()
    if pid:
        count_lock_waits(True)
        return pid
    try:
        _die_with_parent()
        if os.getppid() != parent:      # it ended before the line above
            os._exit(0)
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, 1)
        os.dup2(devnull, 2)
        for k in FAULT_ENV:
            os.environ.pop(k, None)
        quiet_compiles()
        pipeline.FAST = False
        run(cfg, InprocTransport(), frames=1, out_dir=None)
    except BaseException:               # noqa: BLE001 - the parent compiles what is left
        pass
    os._exit(0)


def end_compile_helper(pid: int, done_cfg: dict | None = None):
    """Wait for compile_helper's child; the wait counts as compile time.
    done_cfg: a run of this config has finished, its kernels are compiled
    (the stamp precompile and compile_helper look for)."""
    if pid:
        t0 = time.perf_counter()
        try:
            os.waitpid(pid, 0)
        except ChildProcessError:
            pass
        count_lock_waits(False, time.perf_counter() - t0)
    stamp = kernels_stamp(done_cfg) if done_cfg is not None else None
    if stamp is not None and not stamp.exists():
        stamp.write_text(f"{time.time()!r}\n")


def _die_with_parent():
    """Linux: SIGKILL this process when its parent ends (PR_SET_PDEATHSIG),
    so no helper outlives a killed command."""
    try:
        ctypes.CDLL(None).prctl(1, signal.SIGKILL, 0, 0, 0)
    except (OSError, AttributeError):
        pass


def launch(worker_args: list[str], np_: int, timeout: float | None = None, progress=None,
           compiled_s: float = 0.0) -> int:
    """progress: called as progress(frames done, virtual s, wall s) when
    rank 0 reports a frame done (it reports when TERMINAL_ENV is set);
    compiled_s: the seconds this process spent compiling the kernels before
    (rank 0's summary shows them on their own line)."""
    status = tempfile.mkdtemp(prefix="mannavisa-")
    env = dict(os.environ)
    env[STATUS_ENV] = status
    # rank 0's summary: the wall time from this command's start
    env[START_ENV] = repr(process_start())
    env[COMPILED_ENV] = repr(float(compiled_s))
    env.pop(TERMINAL_ENV, None)
    if terminal():
        env[TERMINAL_ENV] = "1"
    env.setdefault("PYTHONUNBUFFERED", "1")
    # every rank keeps a connection to this socket open: the kernel closes
    # a dead process's connection at once, so the first connection that
    # closes without "done" names the rank that died first, before mpiexec
    # has cleaned up the others
    srv = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    srv.bind(os.path.join(status, "ctl.sock"))
    srv.listen(256)
    closed: list[tuple[int, int]] = []        # (rank, pid) in order of loss
    closed_at: dict = {}                      # (rank, pid) -> wall time it closed
    done_frames: list = []                    # rank 0's last progress report
    watch = threading.Thread(target=_watch_sockets, args=(srv, closed, closed_at, done_frames),
                             daemon=True)
    watch.start()
    # Each rank starts as a small shell: the inner one records its pid under
    # the PMI rank and execs Python (same pid), so a rank killed while Python
    # still starts up can be named; the outer one waits and records the exit
    # status (128+N: killed by signal N), so a rank killed after it said
    # "done" is told from the ranks mpiexec killed next, then re-raises the
    # signal so mpiexec ends the job as before. The module name comes from
    # the environment so that the shells do not look like workers.
    env["MANNAVISA_PY"], env["MANNAVISA_MOD"] = sys.executable, "mannavisa.worker"
    sh = shutil.which("sh") or "/bin/sh"
    inner = 'echo $$ > "$MANNAVISA_STATUS_DIR/rank$PMI_RANK.spawn"; exec "$MANNAVISA_PY" -m "$MANNAVISA_MOD" "$@"'
    outer = (f'"$0" -c \'{inner}\' mannavisa-rank "$@"; s=$?; '
             'echo $s > "$MANNAVISA_STATUS_DIR/.rank$PMI_RANK.exit" && '
             'mv "$MANNAVISA_STATUS_DIR/.rank$PMI_RANK.exit" "$MANNAVISA_STATUS_DIR/rank$PMI_RANK.exit"; '
             '[ $s -gt 128 ] && kill -$((s - 128)) $$; exit $s')
    cmd = [find_mpiexec(), "-n", str(np_), sh, "-c", outer, sh, *worker_args]
    proc = subprocess.Popen(cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            start_new_session=True)
    signals = {}
    lines = []
    said = set()                 # lines every rank may print, shown once
    if notice_said():            # this process compiled first and said so
        said.add(NOTICE)

    def pump(stream, sink):
        for line in stream:
            # hydra's "PID N" is not the first process that died (it names
            # rank 0 whoever was killed): the ranks' shells say which
            m = (re.search(r"KILLED BY SIGNAL: (\d+)", line)
                 or re.search(r"\(signal (\d+)\)", line) or re.search(r"EXIT CODE: (\d+)", line))
            if m:
                signals.setdefault("sig", int(m.group(1)))
            if line.startswith("=") or "BAD TERMINATION" in line or "YOUR APPLICATION" in line \
                    or "typically refers to a problem" in line or "FAQ page" in line \
                    or not line.strip() or "MPI_Abort" in line or re.match(r"Abort\(\d+\)", line) \
                    or _SHELL_REPORT.match(line):
                continue
            if line.rstrip("\n") == NOTICE:
                if NOTICE in said:
                    continue
                said.add(NOTICE)
            lines.append(line)
            # a progress bar on the terminal steps aside for the line
            with tqdm.external_write_mode(file=sink):
                sink.write(line)
                sink.flush()
    # mpiexec reports a dead process on stdout: read both streams
    ths = [threading.Thread(target=pump, args=(proc.stdout, sys.stdout), daemon=True),
           threading.Thread(target=pump, args=(proc.stderr, sys.stderr), daemon=True)]
    for th in ths:
        th.start()
    lost = None
    lost_at = None
    pids_at_loss: dict[int, int] = {}
    spawned: dict[int, int] = {}             # rank -> pid, recorded by the shim
    # SIGTERM (timeout, systemd, scancel) ends the job like Ctrl-C
    old_term = signal.signal(signal.SIGTERM, _raise_terminated)
    t0 = time.monotonic()
    shown = None
    try:
        while proc.poll() is None:
            time.sleep(0.1)
            if progress is not None and done_frames and done_frames[-1] != shown:
                shown = done_frames[-1]
                progress(*shown)
            pids = _pids(status)
            spawned.update(_pids(status, "spawn"))
            if lost is None and closed:
                lost, lost_at = closed[0], time.monotonic()
                pids_at_loss.update(pids)
            if lost is None:
                k = _killed(status)
                if k:
                    r = k[0][1]
                    lost, lost_at = (r, pids.get(r, spawned.get(r, -1))), time.monotonic()
                    pids_at_loss.update(pids)
            if lost is None:
                for r, pid in sorted({**spawned, **pids}.items()):
                    if not _alive(pid) and not Path(status, f"rank{r}.done").exists():
                        lost, lost_at = (r, pid), time.monotonic()
                        pids_at_loss.update(pids)
                        break
            if lost is not None and time.monotonic() - lost_at > GRACE_S:
                break
            if timeout is not None and time.monotonic() - t0 > timeout:
                lost = lost or (-1, -1)
                break
    except (KeyboardInterrupt, _Terminated):
        _kill(proc)
        raise KeyboardInterrupt from None
    finally:
        signal.signal(signal.SIGTERM, old_term)
    spawned.update(_pids(status, "spawn"))
    if not pids_at_loss:
        pids_at_loss.update(_pids(status))
    _kill(proc)
    for th in ths:
        th.join(timeout=2.0)
    killed = _killed(status)                  # [(time, rank, signal)], first first
    known = {**spawned, **pids_at_loss}
    rc = proc.returncode if proc.returncode is not None else 1
    err = _first_error(status)
    after = _first_error(status, "after")     # errors that followed a lost peer
    erred = {int(p.stem[4:]): p.stat().st_mtime for p in Path(status).glob("rank*.err")}
    spoke = set(erred) | {int(p.stem[4:]) for p in Path(status).glob("rank*.after")}
    silent = [c for c in closed if c[0] not in spoke]
    deaths = ([closed_at.get(silent[0], 0.0)] if silent else []) + [k[0] for k in killed[:1]]
    if deaths and erred and min(deaths) < min(erred.values()):
        err = None      # a rank died without a word before any error: that is the cause
    shutil.rmtree(status, ignore_errors=True)
    if err:
        print(f"mannavisa: error: {err}", file=sys.stderr)
        return rc or 1
    if killed:          # the exit status the rank's shell saw: the first rank killed
        _, r, sig = killed[0]
        lost = (r, known.get(r, -1))
        signals["sig"] = sig
        # mpiexec's status is that of the rank it saw end first, which may be
        # a survivor's abort (1): the job ends with the lost rank's signal, as
        # mpiexec's own status says when the killed rank is seen first
        rc = sig
    elif silent:
        lost = silent[0]
    elif closed:
        lost = closed[0]
    elif after:         # no loss on record after all: the error is all there is
        print(f"mannavisa: error: {after}", file=sys.stderr)
        return rc or 1
    if lost is not None or rc != 0:
        if lost is not None and lost[0] >= 0:
            r, pid = lost
            sig = signals.get("sig")
            how = f"killed by signal {sig}" if sig else "died"
            print(f"mannavisa: error: rank {r} (pid {pid}) {how}; job ended", file=sys.stderr)
        elif lost is not None:
            print(f"mannavisa: error: job timed out after {timeout} s; job ended", file=sys.stderr)
        else:
            print(f"mannavisa: error: mpiexec exited with status {rc}", file=sys.stderr)
        return rc if rc not in (0, None) else 1
    return 0


class _Terminated(Exception):
    pass


def _raise_terminated(signum, frame):
    raise _Terminated()


_ORPHAN_CLEANUP: list = []      # [(out_dir, frame_files)] of this worker's run


def set_orphan_cleanup(out_dir, frame_files) -> None:
    """What a worker tidies in --out if its launcher dies without cleaning up."""
    _ORPHAN_CLEANUP[:] = [(out_dir, list(frame_files))]


def _watch_launcher(sock):
    """Worker side: the launcher holds the other end of this socket; if it
    closes (launcher SIGKILLed), end this process so no job outlives it. No
    one is left to run clean_partial, so each worker first drops its writes in
    progress and then removes half frames itself (every rank does so after
    its own writes stopped, so the last one sees only whole frames)."""
    try:
        while True:
            data = sock.recv(64)
            if not data:
                break
    except OSError:
        pass
    try:
        abandon_writes()
        for out_dir, frame_files in _ORPHAN_CLEANUP:
            clean_partial(out_dir, frame_files)
    finally:
        os._exit(3)


def _watch_sockets(srv, closed, closed_at, done_frames):
    conns = {}
    srv.setblocking(False)
    while True:
        try:
            rd, _, _ = select.select([srv, *conns], [], [], 0.5)
        except (OSError, ValueError):
            return
        for s in rd:
            if s is srv:
                try:
                    c, _ = srv.accept()
                except OSError:
                    continue
                conns[c] = [b"", None, None, False]
                continue
            st = conns[s]
            try:
                data = s.recv(256)
            except OSError:
                data = b""
            if data:
                st[0] += data
                for line in st[0].split(b"\n")[:-1]:
                    parts = line.split()
                    if parts[:1] == [b"rank"] and len(parts) == 3:
                        st[1], st[2] = int(parts[1]), int(parts[2])
                    elif parts == [b"done"]:
                        st[3] = True
                    elif parts[:1] == [b"progress"] and len(parts) == 4:
                        try:
                            done_frames[:] = [(int(parts[1]), float(parts[2]), float(parts[3]))]
                        except ValueError:
                            pass
                st[0] = st[0].rsplit(b"\n", 1)[-1]
            else:
                if st[1] is not None and not st[3]:
                    closed_at[(st[1], st[2])] = time.time()
                    closed.append((st[1], st[2]))
                s.close()
                del conns[s]


def _pids(status: str, kind: str = "pid") -> dict[int, int]:
    out = {}
    for p in Path(status).glob(f"rank*.{kind}"):
        try:
            pid = int(p.read_text().strip() or 0)
        except ValueError:
            continue
        if pid > 0:            # a file being written reads empty: skip it
            out[int(p.stem[4:])] = pid
    return out


def _killed(status: str) -> list[tuple[float, int, int]]:
    """Ranks whose shell saw Python end by a signal: (time, rank, signal),
    earliest first (the ranks mpiexec kills afterwards write later, or not
    at all, their shells being killed with them)."""
    out = []
    for p in Path(status).glob("rank*.exit"):
        try:
            code = int(p.read_text().strip())
            t = p.stat().st_mtime_ns
        except (OSError, ValueError):
            continue
        if code > 128:
            out.append((t / 1e9, int(p.stem[4:]), code - 128))
    return sorted(out)


def _first_error(status: str, kind: str = "err") -> str | None:
    errs = sorted(Path(status).glob(f"rank*.{kind}"), key=lambda p: int(p.stem[4:]))
    for p in errs:
        t = p.read_text().strip()
        if t:
            return t
    return None


def _kill(proc):
    try:
        os.killpg(proc.pid, signal.SIGKILL)
    except (ProcessLookupError, PermissionError):
        pass
    try:
        proc.wait(timeout=5)
    except subprocess.TimeoutExpired:
        pass


def clean_partial(out_dir, frame_files=None) -> None:
    """After a failed job: remove temporary files of atomic writes a killed
    rank left behind, and every frame whose set of images is incomplete
    (`frame_files`: the file suffixes one frame writes, e.g. left, right,
    anaglyph), so --out never holds half a frame."""
    out = Path(out_dir)
    for p in [*out.glob(".*.tmp"), *out.glob(f"{CHECKPOINTS}/.*.tmp")]:
        try:
            p.unlink()
        except OSError:
            pass
    if not frame_files:
        return
    frames: dict[str, list[Path]] = {}
    for p in out.glob("frame*-*.png"):
        m = re.fullmatch(r"(frame\d+)-(.+)\.png", p.name)
        if m:
            frames.setdefault(m.group(1), []).append(p)
    want = set(frame_files)
    for files in frames.values():
        if {re.fullmatch(r"frame\d+-(.+)\.png", p.name).group(1) for p in files} != want:
            for p in files:
                try:
                    p.unlink()
                except OSError:
                    pass


_CTL = []


def record_pid(rank: int):
    d = os.environ.get(STATUS_ENV)
    if d:
        tmp = Path(d, f".rank{rank}.pid")
        tmp.write_text(str(os.getpid()))
        os.replace(tmp, Path(d, f"rank{rank}.pid"))
        try:
            s = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
            s.connect(os.path.join(d, "ctl.sock"))
            s.sendall(f"rank {rank} {os.getpid()}\n".encode())
            _CTL.append(s)          # held open for the life of the process
            threading.Thread(target=_watch_launcher, args=(s,), daemon=True).start()
        except OSError:
            pass


def record_done(rank: int):
    d = os.environ.get(STATUS_ENV)
    if d:
        Path(d, f"rank{rank}.done").write_text("")
        for s in _CTL:
            try:
                s.sendall(b"done\n")
            except OSError:
                pass


def report_progress(done: int, virtual_s: float, wall_s: float):
    """Rank 0 under the launcher: a frame is done (the launcher draws the bar)."""
    for s in _CTL:
        try:
            s.sendall(f"progress {done} {virtual_s!r} {wall_s!r}\n".encode())
        except OSError:
            pass


def record_error(rank: int, msg: str, after_loss: bool = False):
    """after_loss: the error came after another rank was lost (a collective
    failing on the dead peer); the launcher then names the lost rank, not
    this error, whatever order their evidence reached it in."""
    d = os.environ.get(STATUS_ENV)
    if d:
        Path(d, f"rank{rank}.{'after' if after_loss else 'err'}").write_text(msg)


def peer_lost(rank: int, wait_s: float = 0.0) -> bool:
    """Worker side, on an error: has another rank of this job died without
    saying done? An MPI error is what a survivor sees when its peer is
    killed, so for one the caller waits up to wait_s for the peer's death to
    show (the kernel closes a killed process's sockets a moment before it
    becomes a zombie); the wait ends as soon as it shows."""
    d = os.environ.get(STATUS_ENV)
    if not d:
        return False
    t_end = time.monotonic() + wait_s
    while True:
        pids = {**_pids(d, "spawn"), **_pids(d)}
        if any(r != rank and not _alive(p) and not Path(d, f"rank{r}.done").exists()
               for r, p in pids.items()):
            return True
        if time.monotonic() >= t_end:
            return False
        time.sleep(0.01)


def await_loss_record(rank: int, wait_s: float = 1.0) -> None:
    """Worker side, before a survivor aborts the job after a lost peer:
    wait (up to wait_s, ending as soon as it shows) until the shell of
    every rank that died without saying done has recorded how it ended
    (rank{r}.exit).  The abort makes mpiexec kill every rank's shell, so a
    survivor aborting first could erase the record that tells the launcher
    the peer was killed by a signal, not a survivor's error."""
    d = os.environ.get(STATUS_ENV)
    if not d:
        return
    t_end = time.monotonic() + wait_s
    while True:
        pids = {**_pids(d, "spawn"), **_pids(d)}
        if all(Path(d, f"rank{r}.exit").exists() for r, p in pids.items()
               if r != rank and not _alive(p) and not Path(d, f"rank{r}.done").exists()):
            return
        if time.monotonic() >= t_end:
            return
        time.sleep(0.01)
