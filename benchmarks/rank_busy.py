"""Where a distributed run's wall time goes, rank by rank, and what that
predicts for N cores.

    python benchmarks/rank_busy.py [--config configs/stereo.toml] [--frames 3] [--np 2,4,8,16]
        [--set section.key=value ...]

For each process count the run goes through the bundled mpiexec (here
oversubscribed: this machine has 2 cores), each rank timing its own parts
in CPU seconds of its main thread, which oversubscription does not
inflate (`mannavisa.system.run.Run.busy_s`: the model's roles manna,
network, visa, collect; the wire's encode and decode; the collectives).
The serial share is what rank 0 does while the others wait on it: the
network model and the frame's collection (compositing, totals, stats,
the trace).  With W the work summed over ranks (everything but waiting)
and S the serial part, N cores give at best W / (S + (W - S) / N)
(Amdahl; the MANNA and VISA work spread evenly over the N - 1 other
ranks).  Frame 0 is left out of the times (each process's start-up:
cached kernels loaded on first call, the first reflectance maps).  Each run's stats (virtual times, bytes, bottleneck) are checked
against an --embedded run of the same config: identical.
"""
from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

PARTS = ("manna", "network", "visa", "collect", "wire", "wait")


def _volatile(st):
    st = dict(st)
    st.pop("wire_bytes", None)       # same for every count; dropped for symmetry with the embedded run
    return st


def worker(args) -> int:
    from mannavisa.config import load_config
    from mannavisa.system.run import Run
    from network.host.transport import MPITransport
    tp = MPITransport()
    cfg = load_config(args.config, args.set)
    r = Run(cfg, tp)
    r.frames_total = args.frames
    for f in range(args.frames):
        if f == 1:
            # frame 0 holds each process's start-up (cached kernels loaded on
            # first call, the first maps): the steady state is frames 1..
            r.busy_s = dict.fromkeys(r.busy_s, 0.0)
        r.frame(f)
    stats = r.stats() if tp.rank == 0 else None
    got = tp.gather_bytes(json.dumps(r.busy_s).encode(), root=0)
    if tp.rank == 0:
        Path(args.worker_out).write_text(json.dumps(
            {"busy": [json.loads(g) for g in got], "stats": _volatile(stats)}))
    return 0


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--config", default=str(ROOT / "configs" / "stereo.toml"))
    ap.add_argument("--frames", type=int, default=4)
    ap.add_argument("--np", default="2,4,8,16")
    ap.add_argument("--set", action="append", default=["display.width=640", "display.height=512"])
    ap.add_argument("--worker-out", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.worker_out:
        return worker(args)
    from mannavisa.config import load_config
    from mannavisa.launch import find_mpiexec
    from mannavisa.system.run import run
    from network.host.transport import InprocTransport
    ref, _ = run(load_config(args.config, args.set), InprocTransport(), frames=args.frames)
    ref = _volatile(ref)
    mpiexec = find_mpiexec()
    print(f"{args.config} x {args.frames} frames, {' '.join(args.set)}")
    print(f"{'np':>3} {'rank0 net+collect s':>20} {'manna s':>8} {'visa s':>8} {'wire s':>8} "
          f"{'work W s':>9} {'serial':>7}  predicted speed-up on N cores (N = np)  same as embedded")
    for n in [int(x) for x in args.np.split(",")]:
        with tempfile.TemporaryDirectory() as tmp:
            out = Path(tmp) / "busy.json"
            cmd = [mpiexec, "-n", str(n), sys.executable, __file__, "--config", args.config,
                   "--frames", str(args.frames), "--worker-out", str(out)]
            for s in args.set:
                cmd += ["--set", s]
            subprocess.run(cmd, check=True, cwd=ROOT, timeout=3600)
            res = json.loads(out.read_text())
        busy = res["busy"]
        tot = {p: sum(b[p] for b in busy) for p in PARTS}
        serial = busy[0]["network"] + busy[0]["collect"]
        work = sum(tot[p] for p in PARTS if p != "wait")     # CPU in collectives is not work
        share = serial / work if work else 0.0
        pred = work / (serial + (work - serial) / n) if work else 0.0
        same = res["stats"] == json.loads(json.dumps(ref))
        print(f"{n:>3} {serial:>20.3f} {tot['manna']:>8.3f} {tot['visa']:>8.3f} {tot['wire']:>8.3f} "
              f"{work:>9.3f} {share:>7.1%}  {pred:>5.2f}x  {'yes' if same else 'NO'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
