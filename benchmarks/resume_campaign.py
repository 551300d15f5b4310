"""Resume campaign: kill long runs at a random frame, resume them, and
check the result against a run that was never interrupted.

One uninterrupted `mannavisa run configs/stereo.toml --np 2 --frames 300`
(small display, see DEFAULT_SET) is the baseline.  Each repetition runs
the same job on 2 or 3 processes (drawn) with the default checkpoint
interval (every 50 frames), kills it at a frame F drawn uniformly from
50..frames-1 (from the first checkpoint on: a run killed before it has
nothing to resume) in one of three ways, in turn:

* rank:     MANNAVISA_FAULT=kill@R@F, a random rank R SIGKILLs itself at
            the start of frame F;
* sigkill:  SIGKILL of the `mannavisa run` launcher once frame F's
            anaglyph is on disk (its workers notice and end);
* sigterm:  SIGTERM of the launcher at that moment (it ends the job);

then waits until no process of the job is left, checks that --out holds
no temporary file and at most two checkpoints, and resumes with
`mannavisa run --resume DIR` on the same process count, on another
(2 <-> 3) or --embedded (drawn).  The final DIR must equal the
baseline's: every image byte for byte, config.toml, and stats.json but
for wall_time_s and processes.  One line per repetition, then a summary:

    python benchmarks/resume_campaign.py                  # 50 runs of 300 frames
    python benchmarks/resume_campaign.py -n 3 --frames 120 --json
"""
from __future__ import annotations

import argparse
import filecmp
import json
import os
import random
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
CONFIG = ROOT / "configs" / "stereo.toml"
#: 48x32 stereo, 2 MANNA nodes, 45-entry maps recomputed and sent every
#: frame, the sphere spun 7 deg/frame: every kind of state that spans
#: frames changes every frame, and a 300-frame run takes ~40 s on the
#: shared 2-core machine (the full 1280x1024 display would take hours)
DEFAULT_SET = ("display.width=48", "display.height=32", "system.manna_nodes=2", "visa.rm_size=45",
               "system.rm_every_frame=true", "scene.spin_deg_per_frame=7")
EVERY = 50
KINDS = ("rank", "sigkill", "sigterm")


def mannavisa() -> list[str]:
    return [sys.executable, "-m", "mannavisa.cli"]


def job_args(out: Path, frames: int, overrides) -> list[str]:
    a = [str(CONFIG), "--out", str(out), "--frames", str(frames)]
    for o in overrides:
        a += ["--set", o]
    return a


def procs_of(out: Path) -> list[int]:
    """Processes whose command line names --out (the launcher, mpiexec, workers)."""
    key = str(out).encode()
    pids = []
    for p in Path("/proc").iterdir():
        if not p.name.isdigit() or int(p.name) == os.getpid():
            continue
        try:
            if key in (p / "cmdline").read_bytes():
                pids.append(int(p.name))
        except OSError:
            pass
    return pids


def wait_gone(out: Path, limit: float = 30.0) -> float:
    t0 = time.monotonic()
    while procs_of(out) and time.monotonic() - t0 < limit:
        time.sleep(0.05)
    return time.monotonic() - t0


def frames_done(out: Path) -> int:
    """Complete frames in out (an anaglyph is the last file of a frame)."""
    return len(list(out.glob("frame*-anaglyph.png")))


def compare(base: Path, out: Path) -> list[str]:
    """Differences between two run directories (checkpoints aside)."""
    fa = sorted(p.name for p in base.iterdir() if p.is_file())
    fb = sorted(p.name for p in out.iterdir() if p.is_file())
    if fa != fb:
        return [f"files differ: {sorted(set(fa) ^ set(fb))[:5]}"]
    bad = []
    for n in fa:
        if n == "stats.json":
            ja, jb = (json.loads((d / n).read_text()) for d in (base, out))
            for j in (ja, jb):
                j.pop("wall_time_s")
                j.pop("processes")
            if ja != jb:
                bad.append(n)
        elif not filecmp.cmp(base / n, out / n, shallow=False):
            bad.append(n)
    return bad


def one(i: int, rng: random.Random, tmp: Path, base: Path, frames: int, overrides, log) -> dict:
    kind = KINDS[i % len(KINDS)]
    np_before = rng.choice((2, 3))
    kill_frame = rng.randrange(EVERY, frames)
    after = rng.choice(("same", "other", "embedded"))
    out = tmp / f"run{i:03d}"
    env = dict(os.environ)
    t0 = time.monotonic()
    rank = None
    if kind == "rank":
        rank = rng.randrange(np_before)
        env["MANNAVISA_FAULT"] = f"kill@{rank}@{kill_frame}"
    proc = subprocess.Popen(mannavisa() + ["run", *job_args(out, frames, overrides), "--np", str(np_before)],
                            env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    if kind != "rank":
        sig = signal.SIGKILL if kind == "sigkill" else signal.SIGTERM
        target = out / f"frame{kill_frame:04d}-anaglyph.png"
        while proc.poll() is None and not target.exists():
            time.sleep(0.01)
        if proc.poll() is None:
            os.kill(proc.pid, sig)
    err = proc.communicate()[1]
    rc1 = proc.returncode
    linger = wait_gone(out)
    first_wall = time.monotonic() - t0
    reached = frames_done(out)
    tmps = [str(p.relative_to(out)) for p in [*out.glob(".*.tmp"), *out.glob("checkpoints/.*.tmp")]]
    ckpts = sorted(p.name for p in (out / "checkpoints").glob("*.ckpt"))
    finished = (out / "stats.json").exists()
    if after == "embedded":
        how = ["--embedded"]
    elif after == "other":
        how = ["--np", str(5 - np_before)]
    else:
        how = ["--np", str(np_before)]
    t1 = time.monotonic()
    res = subprocess.run(mannavisa() + ["run", "--resume", str(out), *how], capture_output=True, text=True)
    resume_wall = time.monotonic() - t1
    diffs = compare(base, out)
    r = {"i": i, "kind": kind, "np_before": np_before, "rank": rank, "kill_frame": kill_frame,
         "frames_on_disk_at_kill": reached, "exit_killed": rc1, "finished_before_kill": finished,
         "stderr_killed": err.strip().splitlines()[-1:] if err.strip() else [],
         "processes_lingered_s": round(linger, 2), "tmp_left": tmps, "checkpoints": ckpts,
         "resume": " ".join(how), "resumed_from": ckpts[-1] if ckpts else None,
         "exit_resume": res.returncode, "resume_stderr": res.stderr.strip().splitlines()[-1:],
         "differences": diffs, "first_wall_s": round(first_wall, 2), "resume_wall_s": round(resume_wall, 2)}
    r["ok"] = (not diffs and res.returncode == 0 and not tmps and len(ckpts) <= 2
               and (finished or rc1 != 0))
    if log:
        who = f"rank {rank}" if kind == "rank" else f"launcher {kind.upper()}"
        log(f"{i:3d} np {np_before} {who:17s} at frame {kill_frame:3d} ({reached:3d} on disk, exit {rc1}) "
            f"-> resume {' '.join(how):10s} from {r['resumed_from']}: "
            f"{'identical' if not diffs else 'DIFFERENT ' + str(diffs[:3])}, exit {res.returncode}"
            f"{'' if r['ok'] else '  NOT OK'}  ({first_wall:.0f} + {resume_wall:.0f} s)")
    return r


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("-n", type=int, default=50, help="killed and resumed runs (default 50)")
    ap.add_argument("--frames", type=int, default=300, help="frames per run (default 300)")
    ap.add_argument("--seed", type=int, default=1994)
    ap.add_argument("--set", dest="overrides", action="append", default=None, metavar="SECTION.KEY=VALUE",
                    help="replace the small-display overrides (DEFAULT_SET)")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args(argv)
    overrides = tuple(args.overrides) if args.overrides else DEFAULT_SET
    if args.frames <= EVERY:
        ap.error(f"--frames must exceed {EVERY} (the first checkpoint)")
    rng = random.Random(args.seed)
    log = None if args.json else (lambda s: print(s, flush=True))
    t0 = time.monotonic()
    with tempfile.TemporaryDirectory(prefix="resume-campaign-") as d:
        tmp = Path(d)
        base = tmp / "base"
        tb = time.monotonic()
        p = subprocess.run(mannavisa() + ["run", *job_args(base, args.frames, overrides), "--np", "2"],
                           capture_output=True, text=True)
        if p.returncode != 0:
            print(p.stderr, file=sys.stderr)
            return 1
        base_wall = time.monotonic() - tb
        if log:
            log(f"uninterrupted run: {args.frames} frames, np 2, {base_wall:.1f} s wall")
        res = [one(i, rng, tmp, base, args.frames, overrides, log) for i in range(args.n)]
    wall = time.monotonic() - t0
    s = {"runs": len(res), "identical": sum(not r["differences"] for r in res),
         "ok": sum(r["ok"] for r in res),
         "by_kind": {k: sum(r["kind"] == k for r in res) for k in KINDS},
         "resumed_on": {k: sum(r["resume"] == k for r in res) for k in sorted({r["resume"] for r in res})},
         "other_process_count": sum(r["resume"] != f"--np {r['np_before']}" for r in res),
         "finished_before_kill": sum(r["finished_before_kill"] for r in res),
         "tmp_left": sum(bool(r["tmp_left"]) for r in res),
         "frames": args.frames, "overrides": list(overrides), "baseline_wall_s": round(base_wall, 1),
         "wall_s": round(wall, 1)}
    if args.json:
        print(json.dumps({"summary": s, "runs": res}, indent=2))
    else:
        print(f"{s['identical']}/{s['runs']} resumed runs identical to the uninterrupted one "
              f"({s['ok']} ok: exit 0, no temporary file, at most 2 checkpoints); kills: "
              f"{s['by_kind']['rank']} rank SIGKILL, {s['by_kind']['sigkill']} launcher SIGKILL, "
              f"{s['by_kind']['sigterm']} launcher SIGTERM; {s['other_process_count']} resumed on another "
              f"process count ({s['resumed_on']}); {s['finished_before_kill']} had finished before the "
              f"kill; wall {wall:.0f} s")
    return 0 if s["ok"] == s["runs"] else 1


if __name__ == "__main__":
    sys.exit(main())
