"""How many examples the property tests pass, test by test.

docs/reliability.md, "random triangles and Z-filter schedules".  Runs
tests/test_hardening_props.py with HARDENING_EXAMPLES=N (the examples per
property; the near-plane and Z-filter properties take 2/3 of it) and
hypothesis' statistics, and prints each test's passing, failing and
invalid examples, the total and the wall time:

    python benchmarks/property_counts.py              # N = 5000 (a few minutes)
    python benchmarks/property_counts.py -n 60        # the default run's count
"""
from __future__ import annotations

import argparse
import os
import re
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
TESTS = "tests/test_hardening_props.py"
# hypothesis' statistics: "tests/x.py::test_y:", then per phase
# "- N passing, M failing, and K invalid test cases"
_TEST = re.compile(r"^(tests/\S+::\S+?):\s*$", re.M)
_PHASE = re.compile(r"(\d+) passing, (\d+) failing, and (\d+) invalid")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("-n", type=int, default=5000, help="HARDENING_EXAMPLES (default 5000)")
    args = ap.parse_args(argv)
    env = dict(os.environ, HARDENING_EXAMPLES=str(args.n))
    t0 = time.monotonic()
    p = subprocess.run([sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", TESTS,
                        "--hypothesis-show-statistics"], cwd=ROOT, env=env, capture_output=True, text=True)
    wall = time.monotonic() - t0
    out = p.stdout
    heads = [(m.start(), m.group(1)) for m in _TEST.finditer(out)]
    rows = []
    for i, (pos, name) in enumerate(heads):
        end = heads[i + 1][0] if i + 1 < len(heads) else len(out)
        passing = failing = invalid = 0
        for ph in _PHASE.finditer(out[pos:end]):
            passing += int(ph.group(1))
            failing += int(ph.group(2))
            invalid += int(ph.group(3))
        rows.append((name.split("::")[-1], passing, failing, invalid))
    print(f"HARDENING_EXAMPLES={args.n}")
    print("| property test | passing | failing | invalid |")
    print("|---|---|---|---|")
    for r in rows:
        print(f"| {r[0]} | {r[1]:,} | {r[2]:,} | {r[3]:,} |")
    tot = [sum(r[i] for r in rows) for i in (1, 2, 3)]
    print(f"| total | {tot[0]:,} | {tot[1]:,} | {tot[2]:,} |")
    summary = [ln for ln in out.splitlines() if re.search(r"\d+ (passed|failed)", ln)]
    print(f"pytest: {summary[-1].strip('= ') if summary else p.returncode}; wall {wall:.0f} s")
    return p.returncode


if __name__ == "__main__":
    sys.exit(main())
