"""Fault campaign: kill a random rank of a multi-process run, many times.

Each repetition runs `mannavisa run configs/stereo.toml --np 3` (160x128,
8 frames) and kills one worker, alternating

* hook:     MANNAVISA_FAULT=kill@RANK@FRAME, rank and frame from the RNG;
* external: os.kill(pid, SIGKILL) of a random live worker (found in /proc,
            rank from its PMI_RANK) a random delay after the workers
            appear (0 .. the fault-free job's length),

and checks what tests/test_fault_injection.py checks (its judge()): exit
status 9 within 10 s of the loss, one stderr line naming the rank, no process of
the job left (mpiexec, hydra_pmi_proxy, workers), no *.tmp in --out and
every PNG/JSON there parses.  One line per fault, then a summary:

    python benchmarks/fault_campaign.py              # 24 faults
    python benchmarks/fault_campaign.py -n 40 --seed 7 --json

A rank killed while still importing used to be reported as "mpiexec
exited with status 9" (fixed: test_rank_killed_during_startup_is_named);
it is counted apart if it comes back, and fails.  An incomplete
frame set left in --out or a survivor's MPI error named instead of the
lost rank (both fixed) count as failures.  A kill that lands after the
victim finished its work (sent "done", or the job completed) counts as
missed and is repeated.
"""
from __future__ import annotations

import argparse
import json
import statistics
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))

import test_fault_injection as T  # noqa: E402


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("-n", type=int, default=24, help="faults to inject (default 24)")
    ap.add_argument("--seed", type=int, default=1994)
    ap.add_argument("--kinds", nargs="*", default=["hook", "external"], choices=["hook", "external"])
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--set", dest="overrides", action="append", default=[], metavar="SECTION.KEY=VALUE",
                    help="replace the small-display overrides (e.g. display.width=640)")
    args = ap.parse_args(argv)
    if args.overrides:
        T.OVERRIDES = tuple(args.overrides)
    t0 = time.monotonic()
    with tempfile.TemporaryDirectory(prefix="fault-campaign-") as d:
        base = T.baseline(Path(d))
        log = None if args.json else (lambda s: print(s, flush=True))
        if log:
            log(f"fault-free job: {base:.2f} s wall; external kills within 0..{max(0.5, base - 0.3):.2f} s "
                f"of the workers appearing")
        res = T.campaign(args.n, args.seed, Path(d), kinds=tuple(args.kinds), span_s=max(0.5, base - 0.3),
                         log=log)
    wall = time.monotonic() - t0
    done = [r for r in res if not r["missed"]]
    after = [r["after_fault_s"] for r in done if r["after_fault_s"] is not None]
    summary = {
        "faults": len(done), "missed": len(res) - len(done),
        "hook": sum(r["kind"] == "hook" for r in done), "external": sum(r["kind"] == "external" for r in done),
        "clean": sum(r["clean"] for r in done), "named": sum(r["named"] for r in done),
        "unnamed_startup": sum(r["unnamed_startup"] for r in done),
        "survivor_blamed": sum(r["survivor_blamed"] and not r["named"] for r in done),
        "killed_after_done": sum(r["after_done"] for r in res),
        "incomplete_frame_sets": sum(bool(r["incomplete_sets"]) for r in done),
        "processes_left": sum(bool(r["left"]) for r in done),
        "bad_files": sum(bool(r["problems"]) for r in done),
        "not_ok": sum(not r["ok"] for r in done),
        "end_after_loss_s": {"median": statistics.median(after) if after else None,
                             "max": max(after) if after else None},
        "baseline_s": base, "wall_s": wall,
    }
    if args.json:
        print(json.dumps({"summary": summary, "faults": res}, indent=2, default=str))
    else:
        s = summary
        print(f"{s['faults']} faults ({s['hook']} hook, {s['external']} external, {s['missed']} missed): "
              f"{s['clean']} clean (exit {T.EXIT_KILLED} within {T.LIMIT_S:.0f} s, nothing left, every file parses), "
              f"{s['named']} named the rank, {s['unnamed_startup']} unnamed start-up kills (bug 1 back: failures), "
              f"{s['survivor_blamed']} blamed a survivor's MPI error, "
              f"{s['incomplete_frame_sets']} left an incomplete frame set, "
              f"{s['processes_left']} left processes, {s['bad_files']} left bad files; "
              f"job ended {s['end_after_loss_s']['median']:.2f} s (median), "
              f"{s['end_after_loss_s']['max']:.2f} s (max) after the loss; wall {wall:.0f} s")
    return 0 if summary["not_ok"] == 0 else 1


if __name__ == "__main__":
    sys.exit(main())
