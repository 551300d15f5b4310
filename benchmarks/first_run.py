"""A new user's first run (issue 23): the README's demo in a fresh clone,
whose numba cache is therefore empty, then the same command again (warm).

    python benchmarks/first_run.py [--runs-warm 3] [--cmd "run configs/stereo.toml --out out/stereo --force"]

Clones this repository's HEAD (`git clone`, so only committed files) into
a temporary directory and runs `mannavisa CMD` there with this interpreter
and the clone first on PYTHONPATH (the clone's modules, the clone's
__pycache__: a fresh numba cache; the venv and its packages are not part
of what is timed).  For the first run it reports:

  wall      the whole command, interpreter start to exit
  first     command start to the first frame's images all on disk
  cpu       user + system CPU of the command and every process it started
  compile   the seconds the run's summary reports on its compile line
            (the launcher compiles before any rank starts), and their share
            of the wall time

then the whole command's wall time on the now warm cache (median of
--runs-warm), and the summary's wall-time line of each.
"""
from __future__ import annotations

import argparse
import os
import re
import resource
import shlex
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
DEFAULT = "run configs/stereo.toml --out out/stereo --force"


def _cpu() -> float:
    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    return r.ru_utime + r.ru_stime


def timed(clone: Path, cmd: list[str], out: Path) -> dict:
    env = {k: v for k, v in os.environ.items()
           if k not in ("NUMBA_CACHE_DIR", "MANNAVISA_FAULT") and not k.startswith(("PMI_", "PMIX_"))}
    env["PYTHONPATH"] = str(clone)
    before = set(out.glob("frame0000-*.png")) if out.exists() else set()
    cpu0, t0 = _cpu(), time.perf_counter()
    p = subprocess.Popen([sys.executable, "-m", "mannavisa.cli", *cmd], cwd=clone, env=env,
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, stdin=subprocess.DEVNULL)
    first = None
    while p.poll() is None:
        if first is None and out.exists():
            imgs = [q for q in out.glob("frame0000-*.png") if q not in before]
            if imgs and not list(out.glob(".*.tmp")):
                first = time.perf_counter() - t0
        time.sleep(0.01)
    stdout, stderr = p.communicate()
    wall = time.perf_counter() - t0
    if p.returncode != 0:
        sys.exit(f"first_run: `mannavisa {' '.join(cmd)}` failed ({p.returncode}):\n{stdout}\n{stderr}")
    m = re.search(r"^\s+compile\s+(\d+\.\d+) s", stdout, re.M)
    w = re.search(r"^\s+wall time\s+(.*)$", stdout, re.M)
    return {"wall": wall, "first": first if first is not None else wall, "cpu": _cpu() - cpu0,
            "compile": float(m.group(1)) if m else 0.0, "summary": w.group(1) if w else "?"}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cmd", default=DEFAULT, help=f"mannavisa arguments (default: {DEFAULT!r})")
    ap.add_argument("--runs-warm", type=int, default=3)
    a = ap.parse_args()
    cmd = shlex.split(a.cmd)
    out_rel = cmd[cmd.index("--out") + 1]
    with tempfile.TemporaryDirectory(prefix="first-run-") as tmp:
        clone = Path(tmp, "clone")
        subprocess.run(["git", "clone", "-q", str(ROOT), str(clone)], check=True)
        head = subprocess.run(["git", "-C", str(clone), "rev-parse", "--short", "HEAD"], capture_output=True,
                              text=True).stdout.strip()
        out = clone / out_rel
        cold = timed(clone, cmd, out)
        warm = [timed(clone, cmd, out) for _ in range(a.runs_warm)]
    load = os.getloadavg()
    print(f"mannavisa {a.cmd}  (fresh clone of {head}, {os.cpu_count()} cores, "
          f"load {load[0]:.2f} {load[1]:.2f} {load[2]:.2f})")
    print(f"first run, fresh numba cache: wall {cold['wall']:.1f} s, first image at {cold['first']:.1f} s, "
          f"CPU {cold['cpu']:.1f} s, compile {cold['compile']:.1f} s "
          f"({cold['compile'] / cold['wall']:.0%} of the wall time)")
    print(f"  summary: wall time {cold['summary']}")
    ws = [w["wall"] for w in warm]
    print(f"warm, the whole command: {statistics.median(ws):.2f} s wall (median of {len(ws)}: "
          f"{', '.join(f'{x:.2f}' for x in ws)}), CPU {statistics.median(w['cpu'] for w in warm):.2f} s")
    print(f"  summary: wall time {warm[-1]['summary']}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
