"""Each numba kernel's compile time with a fresh numba cache (issue 23, "less
to compile").

Runs `mannavisa run CONFIG --embedded` (default: the README's stereo demo,
one frame) in a child process whose NUMBA_CACHE_DIR is a new temporary
directory, so every kernel the run calls compiles, and records numba's own
compile events ("numba:compile", one per dispatcher and signature): per
kernel and signature the time spent compiling it, exclusive of the kernels
it compiled on the way (a caller compiles a non-inlined callee first), and
inclusive.  Then the same command once more on the now warm cache (nothing
compiles: the cost of loading the cached kernels).  Prints a table, the
total, and with --json the rows.

    python benchmarks/compile_time.py [--config configs/stereo.toml] [--np N] [--json]

--np N runs the distributed form instead (`mannavisa run --np N`): the
compile events of every process are summed (the CPU the first run spends
compiling, whatever the process count).
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
LOG_ENV = "MANNAVISA_COMPILE_LOG"


def _install_log(path: str):
    """In the measured process: append one JSON line per finished compile."""
    from numba.core import event

    stack: list[list] = []              # [name, t0, nested seconds]

    class Log(event.Listener):
        def on_start(self, ev):
            d = ev.data["dispatcher"]
            name = f"{d.py_func.__module__}.{d.py_func.__qualname__}"
            stack.append([name, time.perf_counter(), 0.0, str(ev.data.get("args"))])

        def on_end(self, ev):
            name, t0, nested, sig = stack.pop()
            dt = time.perf_counter() - t0
            if stack:
                stack[-1][2] += dt
            with open(path, "a") as f:
                f.write(json.dumps({"kernel": name, "sig": sig, "incl_s": dt, "excl_s": dt - nested,
                                    "pid": os.getpid()}) + "\n")

    event.register("numba:compile", Log())


SITE = f"""import os, sys
if os.environ.get({LOG_ENV!r}):
    sys.path.insert(0, {str(Path(__file__).resolve().parent)!r})
    import compile_time
    compile_time._install_log(os.environ[{LOG_ENV!r}])
"""


def measure(config: str, np_: int | None, tmp: str, log: str, out: str) -> float:
    """Wall time of the command; every process it starts (the ranks too)
    logs its compiles, through a sitecustomize on PYTHONPATH."""
    site = Path(tmp, "site")
    site.mkdir(exist_ok=True)
    (site / "sitecustomize.py").write_text(SITE)
    env = dict(os.environ, NUMBA_CACHE_DIR=os.path.join(tmp, "numba-cache"), **{LOG_ENV: log})
    env.pop("MANNAVISA_FAULT", None)
    env["PYTHONPATH"] = os.pathsep.join(p for p in (str(site), env.get("PYTHONPATH")) if p)
    args = ["run", config, "--out", out, "--force"] + (["--np", str(np_)] if np_ else ["--embedded"])
    t0 = time.perf_counter()
    r = subprocess.run([sys.executable, "-m", "mannavisa.cli", *args], env=env, cwd=ROOT,
                       capture_output=True, text=True, stdin=subprocess.DEVNULL)
    wall = time.perf_counter() - t0
    if r.returncode != 0:
        sys.exit(f"compile_time: the run failed:\n{r.stdout}\n{r.stderr}")
    return wall


def rows_of(log: str) -> list[dict]:
    p = Path(log)
    return [json.loads(line) for line in p.read_text().splitlines()] if p.exists() else []


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--config", default="configs/stereo.toml")
    ap.add_argument("--np", type=int, default=None, help="distributed run of N processes (default --embedded)")
    ap.add_argument("--json", action="store_true")
    a = ap.parse_args()
    with tempfile.TemporaryDirectory(prefix="compile-time-") as tmp:
        out = os.path.join(tmp, "out")
        cold_log, warm_log = os.path.join(tmp, "cold.jsonl"), os.path.join(tmp, "warm.jsonl")
        cold = measure(a.config, a.np, tmp, cold_log, out)
        warm = measure(a.config, a.np, tmp, warm_log, out)
        rows, again = rows_of(cold_log), rows_of(warm_log)
    agg: dict = {}
    for r in rows:
        k = (r["kernel"], r["sig"])
        e = agg.setdefault(k, {"kernel": r["kernel"], "sig": r["sig"], "compiles": 0, "excl_s": 0.0,
                               "incl_s": 0.0})
        e["compiles"] += 1
        e["excl_s"] += r["excl_s"]
        e["incl_s"] += r["incl_s"]
    table = sorted(agg.values(), key=lambda e: -e["excl_s"])
    total = sum(e["excl_s"] for e in table)
    how = f"--np {a.np}" if a.np else "--embedded"
    if a.json:
        print(json.dumps({"config": a.config, "how": how, "cold_wall_s": cold, "warm_wall_s": warm,
                          "compile_s": total, "recompiled_warm": len(again), "kernels": table}, indent=2))
        return 0
    print(f"mannavisa run {a.config} {how}, fresh numba cache: {cold:.1f} s wall; "
          f"warm cache: {warm:.1f} s wall ({len(again)} compiles)")
    print(f"{'kernel':58s} {'n':>2s} {'excl s':>7s} {'incl s':>7s}  signature")
    for e in table:
        sig = e["sig"] if len(e["sig"]) <= 70 else e["sig"][:67] + "..."
        print(f"{e['kernel'][-58:]:58s} {e['compiles']:2d} {e['excl_s']:7.2f} {e['incl_s']:7.2f}  {sig}")
    print(f"{'total (exclusive times summed over every process)':58s} {sum(e['compiles'] for e in table):2d} "
          f"{total:7.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
