"""Wall time of `mannavisa study sensitivity` (issue 11: `--samples 32` on
configs/mono.toml within 3 minutes on the 2-core machine), and what the
study's timing-only points save.

    python benchmarks/sensitivity.py [--samples 32] [--jobs 2] [--repeat 3] [--skip-study] [--keep DIR]

1. study: the whole command, interpreter start to exit, in a fresh
   process, into a temporary directory; prints its wall time, the CPU
   time of its process tree (which machine load does not inflate), the
   points it ran and its summary lines.
2. point: one study point as the study runs it (the distributed
   emulation, 1 frame, and the VISA alone on frame 0, timing only, the
   worker's mesh, node shares and VISA-alone parameter sets reused),
   timing only without that reuse, and the same point with what an image
   needs (shading, the reflectance maps, the PNG of each run written):
   medians of --repeat alternating runs in this process, after a warm-up.
"""
from __future__ import annotations

import argparse
import json
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
CONFIG = ROOT / "configs" / "mono.toml"


def study(samples: int, jobs: int, keep: str | None) -> dict:
    with tempfile.TemporaryDirectory(prefix="mv-sens-") as tmp:
        out = Path(keep) if keep else Path(tmp) / "out"
        cmd = [sys.executable, "-m", "mannavisa.cli", "study", "sensitivity", str(CONFIG), "--out", str(out),
               "--samples", str(samples), "--jobs", str(jobs), "--force"]
        r0 = resource.getrusage(resource.RUSAGE_CHILDREN)
        t0 = time.perf_counter()
        p = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True)
        wall = time.perf_counter() - t0
        r1 = resource.getrusage(resource.RUSAGE_CHILDREN)
        if p.returncode != 0:
            raise SystemExit(f"study failed ({p.returncode}): {p.stderr.strip()}")
        s = json.loads((out / "summary.json").read_text())
        # CPU of the whole process tree (the pool's workers are waited for):
        # what the study costs whatever else the machine runs
        cpu = (r1.ru_utime - r0.ru_utime) + (r1.ru_stime - r0.ru_stime)
        return {"wall_s": wall, "cpu_s": cpu, "points": s["points"], "failed": s["failed"],
                "stdout": p.stdout.strip()}


def point(case: str, out_dir: Path) -> float:
    """One point of configs/mono.toml, 1 frame: "study" as the study runs it
    (timing only, the worker's mesh, node shares and VISA-alone parameter
    sets reused), "timing" timing only without the reuse, "image" with what
    an image needs (shading, reflectance maps, both PNGs written)."""
    from mannavisa.config import load_config
    from mannavisa.output import write_png
    from mannavisa.studies.paper import run_figures, visa_rates
    from mannavisa.studies.sensitivity import point_row
    from mannavisa.system.driver import FrameDriver
    t0 = time.perf_counter()
    if case == "study":
        r = point_row(str(CONFIG), [], "baseline", "defaults", [], 1)
        assert not r["error"], r["error"]
        return time.perf_counter() - t0
    shade = case == "image"
    cfg = load_config(CONFIG)
    o = run_figures(cfg, 1, shade=shade)
    cf, = FrameDriver(cfg, channels=1, shade=shade).frame(0)
    visa_rates(cf.stats)
    if shade:
        write_png(out_dir / "run.png", o["run"].images["mono"])
        write_png(out_dir / "visa.png", cf.image)
    return time.perf_counter() - t0


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--samples", type=int, default=32)
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--skip-study", action="store_true")
    ap.add_argument("--keep", metavar="DIR", help="write the study's outputs here (default: a temporary dir)")
    a = ap.parse_args()
    sys.path.insert(0, str(ROOT))
    if not a.skip_study:
        s = study(a.samples, a.jobs, a.keep)
        print(f"study sensitivity configs/mono.toml --samples {a.samples} --jobs {a.jobs}: "
              f"{s['wall_s']:.1f} s wall, {s['points']} points ({s['failed']} failed); "
              f"target 180 s: {'met' if s['wall_s'] <= 180 else 'MISSED'}")
        print(f"  CPU time of the process tree {s['cpu_s']:.1f} s (user + sys); load average at the end "
              f"{os.getloadavg()[0]:.1f} on {os.cpu_count()} cores: on an idle machine the wall time is "
              f"about CPU / jobs plus the serial parts")
        print("  " + s["stdout"].replace("\n", "\n  "))
    cases = ("image", "timing", "study")
    with tempfile.TemporaryDirectory(prefix="mv-sens-pt-") as tmp:
        times = {k: [] for k in cases}
        for k in cases:
            point(k, Path(tmp))                     # warm-up
        for _ in range(a.repeat):
            for k in cases:
                times[k].append(point(k, Path(tmp)))
    med = {k: statistics.median(v) for k, v in times.items()}
    print(f"one point (configs/mono.toml, 1 frame; medians of {a.repeat} alternating runs):")
    print(f"  with shading, reflectance maps and the two PNGs  {med['image']:.3f} s")
    print(f"  timing only                                      {med['timing']:.3f} s "
          f"(saves {med['image'] - med['timing']:.3f} s, {1 - med['timing'] / med['image']:.0%})")
    print(f"  timing only, as the study runs it (mesh, node shares and VISA-alone parameter sets "
          f"reused per worker)  {med['study']:.3f} s (saves {med['image'] - med['study']:.3f} s, "
          f"{1 - med['study'] / med['image']:.0%})")


if __name__ == "__main__":
    main()
