"""Hardening, part 3: a rank killed at a random moment ends the whole
multi-process job quickly, names the rank, leaves no process behind and
no half-written file.

`mannavisa run configs/stereo.toml --out DIR --np 3` on a small display
over several frames; each repetition draws from a seeded RNG either

* "hook": MANNAVISA_FAULT=kill@RANK@FRAME (mannavisa/system/run.py): that rank
  SIGKILLs itself at the start of that frame, or
* "external": after a random delay from the moment the workers appear
  in /proc, os.kill(pid, SIGKILL) of a random live worker (its rank read
  from PMI_RANK in /proc/PID/environ) -- during start-up, a frame, the
  output writes, whatever is going on.

A watcher thread polls /proc every 20 ms for the job's process tree (the
launcher's descendants: mpiexec, hydra_pmi_proxy, the workers), so the
moment the first worker dies is known for both kinds.  Every time:

* the launcher exits with status 9 (EXIT_KILLED: the lost rank's SIGKILL,
  passed on by mpiexec) within LIMIT_S (10 s) of that moment;
* stderr is one line naming the lost rank: "rank R (pid P) killed ...";
* no process of the job is alive afterwards (mpiexec, hydra_pmi_proxy,
  workers; zombies reaped by init count as gone);
* --out holds no *.tmp, every PNG decodes, every JSON/TOML parses and
  frames come in complete sets (anaglyph, left, right).

The default run does REPS_DEFAULT repetitions; the slow test does 24 and
benchmarks/fault_campaign.py any number, printing one row per fault.
"""
from __future__ import annotations

import os
import random
import re
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

import runutil as U

NP = 3
FRAMES = 8
OVERRIDES = (*U.SMALL, "system.manna_nodes=8")
LIMIT_S = 10.0
#: the exit status of a job that lost a rank to SIGKILL (docs/reliability.md)
EXIT_KILLED = 9
CHANNEL_FILES = {"anaglyph", "left", "right"}
REPS_DEFAULT = 3
REPS_SLOW = 24

needs_mpiexec = pytest.mark.skipif(not U.mpiexec().exists(),
                                   reason="no mpiexec next to the Python interpreter")


# ------------------------------------------------------------ /proc helpers
def _stat(pid: int):
    """(state, ppid) or None if gone."""
    try:
        with open(f"/proc/{pid}/stat") as f:
            rest = f.read().rsplit(")", 1)[1].split()
        return rest[0], int(rest[1])
    except (OSError, IndexError, ValueError):
        return None


def _alive(pid: int) -> bool:
    s = _stat(pid)
    return s is not None and s[0] not in ("Z", "X")


def _cmdline(pid: int) -> str:
    try:
        return Path(f"/proc/{pid}/cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace").strip()
    except OSError:
        return ""


def _environ(pid: int) -> dict:
    try:
        env = Path(f"/proc/{pid}/environ").read_bytes().split(b"\0")
    except OSError:
        return {}
    return dict(e.decode(errors="replace").split("=", 1) for e in env if b"=" in e)


def _rank_of(pid: int):
    r = _environ(pid).get("PMI_RANK")
    return int(r) if r is not None else None


def registered(pid: int, rank: int, what: str = "pid") -> bool:
    """Has the worker recorded its pid with the launcher (mannavisa/launch.py
    record_pid: past its imports), or (what="done") finished its work?"""
    d = _environ(pid).get("MANNAVISA_STATUS_DIR")
    return bool(d) and Path(d, f"rank{rank}.{what}").exists()


def _descendants(root: int) -> dict[int, str]:
    kids: dict[int, list[int]] = {}
    for d in Path("/proc").iterdir():
        if d.name.isdigit():
            s = _stat(int(d.name))
            if s is not None:
                kids.setdefault(s[1], []).append(int(d.name))
    out, todo = {}, [root]
    while todo:
        p = todo.pop()
        for c in kids.get(p, ()):
            if c not in out:
                out[c] = _cmdline(c)
                todo.append(c)
    return out


class Watcher(threading.Thread):
    """Polls the job's process tree: every process ever seen, the workers
    by rank, and when the first worker stopped being alive."""

    def __init__(self, root: int, period: float = 0.02):
        super().__init__(daemon=True)
        self.root, self.period = root, period
        self.seen: dict[int, str] = {}
        self.workers: dict[int, int] = {}        # rank -> pid
        self.first_death = None                  # (time, rank, pid)
        self.t_workers = None                    # all NP workers visible
        self.stop = threading.Event()

    def run(self):
        while not self.stop.is_set():
            now = time.monotonic()
            for pid, cmd in _descendants(self.root).items():
                self.seen.setdefault(pid, cmd)
                if "mannavisa.worker" in cmd and pid not in self.workers.values():
                    r = _rank_of(pid)
                    if r is not None:
                        self.workers[r] = pid
            if self.t_workers is None and len(self.workers) == NP:
                self.t_workers = now
            if self.first_death is None:
                for r, pid in self.workers.items():
                    if not _alive(pid):
                        self.first_death = (now, r, pid)
                        break
            time.sleep(self.period)


# ------------------------------------------------------------ output checks
def check_outputs(out: Path) -> list[str]:
    """Problems with what the job left in --out (empty list: clean):
    unreadable files, and frames whose set of images is incomplete."""
    probs = U.unreadable_files(out)
    if not out.exists():
        return probs
    frames: dict[int, set] = {}
    for p in out.glob("frame*.png"):
        m = re.fullmatch(r"frame(\d{4})-(\w+)\.png", p.name)
        if not m:
            probs.append(f"unexpected file {p.name}")
            continue
        frames.setdefault(int(m.group(1)), set()).add(m.group(2))
    for f, chans in sorted(frames.items()):
        if chans != CHANNEL_FILES:
            probs.append(f"frame {f}: incomplete set {sorted(chans)}")
    return probs


# ------------------------------------------------------------ one fault
def baseline(tmp: Path) -> float:
    """Wall time of the fault-free job (s)."""
    t0 = time.monotonic()
    res = U.run_job("stereo", tmp / "baseline", *OVERRIDES, np_=NP, frames=FRAMES, timeout=120)
    assert res.returncode == 0, res
    return time.monotonic() - t0


def inject(kind: str, rng: random.Random, tmp: Path, span_s: float = 3.0) -> dict:
    """Run the job once with one fault of `kind`; returns the outcome
    (rank, moment, exit, wall after the fault, stderr, leftovers, problems)."""
    out = tmp / f"out-{kind}-{rng.randrange(10 ** 9)}"
    env = U.loopback_env()
    fault = None
    if kind == "hook":
        fault = (rng.randrange(NP), rng.randrange(FRAMES))
        env["MANNAVISA_FAULT"] = f"kill@{fault[0]}@{fault[1]}"
    args = U.cli("run", U.config("stereo"), "--out", str(out), "--np", str(NP), "--frames", str(FRAMES),
                 *U.sets(*OVERRIDES))
    t0 = time.monotonic()
    proc = subprocess.Popen(args, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            stdin=subprocess.DEVNULL, start_new_session=True)
    w = Watcher(proc.pid)
    w.start()
    victim = None
    was_registered = True          # the hook fires in a frame: long past start-up
    was_done = False
    if kind == "external":
        delay = rng.uniform(0.0, span_s)
        while w.t_workers is None and proc.poll() is None and time.monotonic() - t0 < 60:
            time.sleep(0.005)
        t_kill_at = (w.t_workers or time.monotonic()) + delay
        while time.monotonic() < t_kill_at and proc.poll() is None:
            time.sleep(0.005)
        live = [(r, p) for r, p in sorted(w.workers.items()) if _alive(p)]
        if live and proc.poll() is None:
            victim = rng.choice(live)
            was_registered = registered(victim[1], victim[0])
            was_done = registered(victim[1], victim[0], "done")
            os.kill(victim[1], signal.SIGKILL)
        fault = (victim[0] if victim else None, round(delay, 3))
    try:
        stdout, stderr = proc.communicate(timeout=60)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)
        stdout, stderr = proc.communicate()
    t_end = time.monotonic()
    time.sleep(0.1)
    w.stop.set()
    w.join(2)
    # what is still alive of the job, after a short grace
    left = []
    t_grace = time.monotonic() + 2.0
    while True:
        left = [(p, c[:80]) for p, c in w.seen.items() if _alive(p)]
        left += [(p, c[:80]) for p, c in U.worker_processes(marker=str(out)) if p not in dict(left)]
        if not left or time.monotonic() > t_grace:
            break
        time.sleep(0.1)
    death = w.first_death
    lines = [ln for ln in stderr.splitlines() if ln.strip()]
    problems = check_outputs(out)
    incomplete = [p for p in problems if "incomplete set" in p]      # (part of problems: a failure)
    rank = fault[0] if kind == "hook" else (victim[0] if victim else None)
    res = {
        "kind": kind, "fault": fault, "rank": rank, "rc": proc.returncode,
        "wall_s": t_end - t0,
        "after_fault_s": (t_end - death[0]) if death else None,
        "first_dead_rank": death[1] if death else None,
        "stderr": stderr.strip(), "left": left, "problems": problems, "incomplete_sets": incomplete,
        "registered": was_registered,
        "frames_written": len(list(out.glob("frame*-left.png"))) if out.exists() else 0,
        "missed": kind == "external" and (victim is None or was_done),
        "after_done": was_done,
        "complete": (proc.returncode == 0 and (out / "stats.json").exists() and not problems
                     and not incomplete and len(list(out.glob("frame*-anaglyph.png"))) == FRAMES),
    }
    if kind == "external" and res["complete"]:
        # killed in the instant after its work was done (it wrote 'done'
        # between our look and the kill): nothing was lost
        res["missed"] = True
        res["after_done"] = victim is not None
    judge(res, lines)
    return res


def judge(res: dict, lines: list[str]) -> dict:
    """The verdict on one fault, as strict as docs/reliability.md: the job
    exits EXIT_KILLED (9: mpiexec passes on the rank's SIGKILL) within
    LIMIT_S of the loss, nothing is left, every file parses ("clean"), and
    stderr is one line naming the lost rank ("named").  A start-up kill
    reported as "mpiexec exited with status N" (bug 1, fixed) and a
    survivor's MPI error named instead of the lost rank (fixed) are counted
    apart, and both fail."""
    rank = res["rank"]
    ok_line = (len(lines) == 1 and rank is not None
               and re.match(rf"^mannavisa: error: rank {rank} \(pid \d+\) killed\b", lines[0]) is not None)
    res["named"] = ok_line
    res["unnamed_startup"] = (not ok_line and not res["registered"] and len(lines) == 1
                              and lines[0].startswith("mannavisa: error: mpiexec exited with status"))
    m = re.match(r"^mannavisa: error: rank (\d+): ", lines[0]) if len(lines) == 1 else None
    res["survivor_blamed"] = bool(m and rank is not None and int(m.group(1)) != rank)
    res["clean"] = bool(res["rc"] == EXIT_KILLED and not res["left"] and not res["problems"]
                        and res["after_fault_s"] is not None and res["after_fault_s"] <= LIMIT_S)
    res["ok"] = bool(res["missed"] or (res["clean"] and ok_line))
    return res


def describe(r: dict) -> str:
    what = (f"kill@{r['fault'][0]}@{r['fault'][1]}" if r["kind"] == "hook"
            else f"SIGKILL rank {r['fault'][0]} at +{r['fault'][1]:.2f} s")
    if r["missed"]:
        return (f"{what}: missed (rank had finished: exit {r['rc']}, stderr {r['stderr'][:100]!r})"
                if r["after_done"] else f"{what}: missed (job already over)")
    aft = f"{r['after_fault_s']:.2f} s" if r["after_fault_s"] is not None else "?"
    verdict = ("clean, rank named" if r["ok"] else
               "NOT CLEAN: rank NOT named (killed during start-up: bug 1 back)" if r["unnamed_startup"]
               else f"NOT CLEAN (exit {r['rc']}, expected {EXIT_KILLED})" if r["rc"] != EXIT_KILLED
               else "NOT CLEAN")
    return (f"{what}: exit {r['rc']} {aft} after the loss, {r['frames_written']} frame(s) kept, "
            f"{verdict}; stderr {r['stderr'][:160]!r}"
            + (f"; left {r['left']}" if r["left"] else "") + (f"; {r['problems']}" if r["problems"] else ""))


def campaign(n: int, seed: int, tmp: Path, kinds=("hook", "external"), span_s: float | None = None,
             log=None):
    rng = random.Random(seed)
    if span_s is None:
        span_s = max(0.5, baseline(tmp) - 0.3)
    results = []
    tries = 0
    while len([r for r in results if not r["missed"]]) < n and tries < 3 * n:
        tries += 1
        kind = kinds[len(results) % len(kinds)]
        r = inject(kind, rng, tmp, span_s)
        results.append(r)
        if log:
            log(describe(r))
    return results


def _assert_all_clean(results):
    bad = [describe(r) for r in results if not r["ok"]]
    assert not bad, "\n".join(bad)
    assert len([r for r in results if not r["missed"]]) >= 1


# ------------------------------------------------------------ tests
def _outcome(**kw):
    base = {"kind": "external", "rank": 2, "rc": EXIT_KILLED, "left": [], "problems": [],
            "after_fault_s": 0.2, "registered": True, "missed": False}
    return {**base, **kw}


NAMED = ["mannavisa: error: rank 2 (pid 4242) killed by signal 9; job ended"]


@pytest.mark.parametrize("what, res, lines, ok", [
    ("named, exit 9", _outcome(), NAMED, True),
    ("exit 1 (docs: every job exits 9)", _outcome(rc=1), NAMED, False),
    ("exit 0", _outcome(rc=0), NAMED, False),
    ("start-up kill unnamed (bug 1)", _outcome(registered=False),
     ["mannavisa: error: mpiexec exited with status 9"], False),
    ("a survivor blamed", _outcome(), ["mannavisa: error: rank 0: Exception: See the MPI_ERROR field"], False),
    ("two stderr lines", _outcome(), NAMED * 2, False),
    ("too slow", _outcome(after_fault_s=LIMIT_S + 1), NAMED, False),
    ("a process left", _outcome(left=[(123, "mpiexec")]), NAMED, False),
    ("missed: the kill came after the work", _outcome(missed=True, rc=0), [], True),
])
def test_campaign_verdict_as_strict_as_the_docs(what, res, lines, ok):
    """judge() on outcomes of each kind: only a job that exits 9, names the
    lost rank in one line and leaves nothing counts as clean."""
    assert judge(res, lines)["ok"] is ok, what


@pytest.mark.slow      # 3 faulted jobs; the default run kills ranks in the named cases below
@pytest.mark.mpi
@needs_mpiexec
def test_random_rank_killed_default(tmp_path):
    """REPS_DEFAULT faults (hook, external, hook) from a fixed seed."""
    res = campaign(REPS_DEFAULT, seed=20240, tmp=tmp_path, span_s=2.0, log=print)
    _assert_all_clean(res)


@pytest.mark.mpi
@needs_mpiexec
@pytest.mark.slow
def test_random_rank_killed_campaign(tmp_path):
    res = campaign(REPS_SLOW, seed=1994, tmp=tmp_path, log=print)
    _assert_all_clean(res)
    assert len([r for r in res if not r["missed"]]) >= 20


@pytest.mark.mpi
@needs_mpiexec
@pytest.mark.parametrize("rank", [pytest.param(0, marks=pytest.mark.slow), 2])
def test_rank_killed_during_startup_is_named(tmp_path, rank):
    """SIGKILL of a worker as soon as it appears in /proc (still
    importing, before it has registered with the launcher)."""
    out = tmp_path / "out"
    args = U.cli("run", U.config("stereo"), "--out", str(out), "--np", str(NP), "--frames", "2",
                 *U.sets(*OVERRIDES))
    proc = subprocess.Popen(args, env=U.loopback_env(), stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, stdin=subprocess.DEVNULL, start_new_session=True)
    w = Watcher(proc.pid, period=0.005)
    w.start()
    t0 = time.monotonic()
    while rank not in w.workers and time.monotonic() - t0 < 30:
        time.sleep(0.002)
    assert rank in w.workers, "worker never appeared"
    os.kill(w.workers[rank], signal.SIGKILL)
    t_kill = time.monotonic()
    stdout, stderr = proc.communicate(timeout=60)
    after = time.monotonic() - t_kill
    w.stop.set()
    w.join(2)
    time.sleep(0.5)
    left = [(p, c[:60]) for p, c in w.seen.items() if _alive(p)]
    lines = [ln for ln in stderr.splitlines() if ln.strip()]
    assert proc.returncode == EXIT_KILLED and not left and after <= LIMIT_S, (proc.returncode, left, after)
    assert check_outputs(out) == []
    assert len(lines) == 1 and re.match(rf"^mannavisa: error: rank {rank} \(pid \d+\) killed", lines[0]), \
        f"stderr {stderr!r}"


_KILL_BETWEEN_WRITES = """
import os, signal
if "PMI_RANK" in os.environ:
    _real = os.replace
    def replace(src, dst, *a, **k):
        _real(src, dst, *a, **k)
        if str(dst).endswith("frame0001-left.png"):
            os.kill(os.getpid(), signal.SIGKILL)     # the writer dies between two PNGs of a frame
    os.replace = replace
"""


@pytest.mark.slow      # the default run: test_output_safety's launcher SIGTERMed mid-write, nothing half-written
@pytest.mark.mpi
@needs_mpiexec
def test_killed_between_the_images_of_a_frame_leaves_no_partial_frame(tmp_path):
    """The rank writing frame 1's left image dies right after renaming it
    into place: the failed run must not leave frame 1 without its right
    and anaglyph images (it once did: images are written one by one)."""
    site = tmp_path / "site"
    site.mkdir()
    (site / "sitecustomize.py").write_text(_KILL_BETWEEN_WRITES)
    env = U.loopback_env()
    env["PYTHONPATH"] = os.pathsep.join([str(site), *filter(None, [env.get("PYTHONPATH")])])
    out = tmp_path / "out"
    res = U.run_job("stereo", out, *OVERRIDES, np_=NP, frames=4, timeout=60, env=env)
    assert res.returncode != 0 and re.search(r"rank \d+ \(pid \d+\) killed", res.stderr), res
    assert (out / "frame0000-anaglyph.png").exists()           # frame 0 complete: the hook worked
    probs = check_outputs(out)
    assert probs == [], probs


# ------------------------------------------------------------ the launcher's attribution, with a scripted mpiexec
_FAKE_MPIEXEC = r"""
import os, signal, subprocess, sys, time
# fake mpiexec -n N CMD...: starts N copies of the launcher's command (its
# rank shell), each in a process group of its own like hydra's proxy, with
# the Python the shell starts replaced by one that runs the rank script
n = int(sys.argv[2])
fakepy = os.path.join(os.path.dirname(os.path.abspath(__file__)), "fakepy")
with open(fakepy, "w") as f:
    f.write(f'#!/bin/sh\nexec "{sys.executable}" -c "$FAKE_RANK_SCRIPT"\n')
os.chmod(fakepy, 0o755)
kids = []
for r in range(n):
    env = dict(os.environ, PMI_RANK=str(r), PMI_SIZE=str(n), MANNAVISA_PY=fakepy)
    kids.append(subprocess.Popen(sys.argv[3:], env=env, start_new_session=True))
# like hydra: the first rank to end abnormally ends the job
while True:
    for r, k in enumerate(kids):
        rc = k.poll()
        if rc is not None and rc != 0:
            time.sleep(float(os.environ.get("FAKE_KILL_DELAY", "0")))   # hydra's reaction time
            for q in kids:
                try:
                    os.killpg(q.pid, signal.SIGKILL)
                except OSError:
                    pass
            for q in kids:
                q.wait()
            print("=" * 20)
            print("=   BAD TERMINATION OF ONE OF YOUR APPLICATION PROCESSES")
            print(f"=   PID {k.pid} RUNNING AT localhost")
            print(f"=   KILLED BY SIGNAL: {-rc}" if rc < 0 else f"=   EXIT CODE: {rc}")
            sys.stdout.flush()
            sys.exit(-rc if rc < 0 else rc)
    if all(k.poll() == 0 for k in kids):
        sys.exit(0)
    time.sleep(0.01)
"""

_RANK_PRELUDE = """
import os, signal, time
from mannavisa import launch
rank = int(os.environ["PMI_RANK"])
launch.record_pid(rank)

def status(name):
    return os.path.join(os.environ[launch.STATUS_ENV], name)

def after(*names, limit=60.0):
    # the ranks' order by events, not by sleeps a loaded machine reorders:
    # wait until each of the launcher's status files exists
    t_end = time.monotonic() + limit
    while not all(os.path.exists(status(n)) for n in names) and time.monotonic() < t_end:
        time.sleep(0.01)

def everyone_started(n=3):
    after(*[f"rank{r}.pid" for r in range(n)])
"""


def _launch_scripted(tmp_path, monkeypatch, capsys, rank_script: str) -> tuple[int, str]:
    from mannavisa import launch
    fake = tmp_path / "mpiexec"
    fake.write_text(_FAKE_MPIEXEC)
    monkeypatch.setattr(launch, "find_mpiexec", lambda: str(fake))
    monkeypatch.setenv("FAKE_RANK_SCRIPT", _RANK_PRELUDE + rank_script)
    real_popen = subprocess.Popen

    def popen(cmd, *a, **kw):               # run the fake with this interpreter
        if cmd and cmd[0] == str(fake):
            cmd = [sys.executable, str(fake), *cmd[1:]]
        return real_popen(cmd, *a, **kw)

    monkeypatch.setattr(launch.subprocess, "Popen", popen)
    rc = launch.launch(["unused.toml", "--out", str(tmp_path / "o")], 3, timeout=30)
    return rc, capsys.readouterr().err


def test_scripted_launcher_names_a_killed_rank(tmp_path, monkeypatch, capsys):
    """Control for the two below: rank 2 SIGKILLed mid-job -> named."""
    rc, err = _launch_scripted(tmp_path, monkeypatch, capsys, """
if rank == 2:
    everyone_started()          # mid-job: every rank is up
    os.kill(os.getpid(), signal.SIGKILL)
time.sleep(30)
""")
    assert rc == EXIT_KILLED and re.fullmatch(r"mannavisa: error: rank 2 \(pid \d+\) killed by signal 9; "
                                              r"job ended\n", err), (rc, err)


@pytest.mark.slow      # waits out a 1 s delay; the default run: the error recorded before the loss shows
def test_survivor_mpi_error_does_not_hide_the_lost_rank(tmp_path, monkeypatch, capsys):
    monkeypatch.setenv("FAKE_KILL_DELAY", "1.0")
    rc, err = _launch_scripted(tmp_path, monkeypatch, capsys, """
if rank == 2:
    everyone_started()
    os.kill(os.getpid(), signal.SIGKILL)
if rank == 0:
    after("rank2.exit")   # its peer is gone (its shell said so): the next collective fails
    launch.record_error(0, "rank 0: Exception: See the MPI_ERROR field in MPI_Status for the error code")
    raise SystemExit(1)
time.sleep(30)
""")
    assert rc != 0
    assert re.match(r"mannavisa: error: rank 2 \(pid \d+\) killed", err), err


def test_survivor_error_recorded_before_the_loss_shows_still_names_the_lost_rank(tmp_path, monkeypatch, capsys):
    """The race CI once lost: rank 2 is SIGKILLed and rank 0's collective
    fails at once, but on a loaded machine rank 0's error file can be
    stamped before the launcher sees rank 2's socket close or its shell's
    exit file. Rank 0's error follows a dead peer, so it says so, and the
    launcher names rank 2 whatever the stamps' order (set into the past here)."""
    rc, err = _launch_scripted(tmp_path, monkeypatch, capsys, """
if rank == 2:
    everyone_started()
    os.kill(os.getpid(), signal.SIGKILL)
if rank == 0:
    everyone_started()
    lost = launch.peer_lost(0, wait_s=60.0)       # returns once rank 2 is dead
    launch.record_error(0, "rank 0: Exception: See the MPI_ERROR field in MPI_Status for the error code",
                        after_loss=lost)
    p = status("rank0.after" if lost else "rank0.err")
    os.utime(p, (time.time() - 100, time.time() - 100))
    raise SystemExit(1)
time.sleep(30)
""")
    assert rc != 0
    assert re.match(r"mannavisa: error: rank 2 \(pid \d+\) killed", err), err


def test_survivor_error_without_a_lost_peer_is_the_one_shown(tmp_path, monkeypatch, capsys):
    """Control: no rank died, so peer_lost says no and rank 0's error is shown."""
    rc, err = _launch_scripted(tmp_path, monkeypatch, capsys, """
if rank == 0:
    everyone_started()
    launch.record_error(0, "rank 0: ValueError: bad thing", after_loss=launch.peer_lost(0, wait_s=0.2))
    raise SystemExit(1)
time.sleep(30)
""")
    assert rc == 1 and err == "mannavisa: error: rank 0: ValueError: bad thing\n", (rc, err)


def test_rank_killed_after_done_is_the_one_named(tmp_path, monkeypatch, capsys):
    rc, err = _launch_scripted(tmp_path, monkeypatch, capsys, """
if rank == 2:
    everyone_started()
    launch.record_done(2)
    raise SystemExit(0)
if rank == 1:
    after("rank2.done", "rank2.exit")     # after rank 2 ended well
    launch.record_done(1)
    os.kill(os.getpid(), signal.SIGKILL)
time.sleep(30)            # rank 0: still writing its outputs
""")
    # rank 1's work was done, but it died by a signal while rank 0 still
    # worked: the job fails, naming rank 1 (not rank 0, which mpiexec killed
    # next, and not plain success, which would hide the loss)
    assert rc == EXIT_KILLED and re.fullmatch(r"mannavisa: error: rank 1 \(pid \d+\) killed by signal 9; "
                                              r"job ended\n", err), (rc, err)


# ------------------------------------------------------------ the launcher itself killed
@pytest.mark.mpi
@needs_mpiexec
@pytest.mark.slow      # the default run: test_output_safety's launcher SIGTERMed mid-write, nothing left
@pytest.mark.parametrize("sig", ["SIGTERM", "SIGKILL"])
def test_killing_the_launcher_ends_the_job(tmp_path, sig):
    out = tmp_path / "out"
    # frames far beyond the instant of the kill: a process that outlived
    # the launcher would still be rendering at the end of the wait below
    args = U.cli("run", U.config("stereo"), "--out", str(out), "--np", str(NP), "--frames", "4000",
                 *U.sets(*OVERRIDES))
    proc = subprocess.Popen(args, env=U.loopback_env(), stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                            stdin=subprocess.DEVNULL, start_new_session=True)
    w = Watcher(proc.pid)
    w.start()
    try:
        t0 = time.monotonic()
        while (w.t_workers is None or not list(out.glob("frame*.png"))) and time.monotonic() - t0 < 60:
            time.sleep(0.02)
        assert w.t_workers is not None, "workers never appeared"
        os.kill(proc.pid, getattr(signal, sig))
        proc.wait(timeout=30)
        # the job's processes end (formerly 3 s of sleep, then a look: a
        # loaded machine failed it); generous, an orphan renders on
        t_end = time.monotonic() + 20.0
        while any(_alive(p) for p in list(w.seen)) and time.monotonic() < t_end:
            time.sleep(0.05)
        left = [(p, c[:70]) for p, c in w.seen.items() if _alive(p)]
        assert not left, f"{len(left)} processes of the job still running: {left}"
    finally:
        w.stop.set()
        for p in list(w.seen):
            if _alive(p):
                try:
                    os.kill(p, signal.SIGKILL)
                except OSError:
                    pass


def test_survivor_waits_for_the_lost_peers_exit_record(tmp_path, monkeypatch):
    """Before a survivor aborts the job (which makes mpiexec kill every
    rank's shell), it waits for the dead peer's shell to record how it
    ended: the record is written during the wait (at its first pause), and
    the wait ends on it, far below its bound; a peer that said done is not
    waited for."""
    from mannavisa import launch
    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()                                   # a pid that is no longer alive
    (tmp_path / "rank0.pid").write_text(str(os.getpid()))
    (tmp_path / "rank1.pid").write_text(str(dead.pid))
    monkeypatch.setenv(launch.STATUS_ENV, str(tmp_path))
    pauses = []

    def pause(s):                                 # the peer's shell writes its record meanwhile
        pauses.append(s)
        (tmp_path / "rank1.exit").write_text("137\n")
    monkeypatch.setattr(launch.time, "sleep", pause)
    assert launch.peer_lost(0)
    launch.await_loss_record(0, wait_s=3600.0)
    assert len(pauses) == 1                       # it waited, and stopped once the record showed
    (tmp_path / "rank1.exit").unlink()
    (tmp_path / "rank1.done").write_text("")
    launch.await_loss_record(0, wait_s=3600.0)
    assert len(pauses) == 1
