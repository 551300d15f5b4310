"""docs/examples/*.tesh: commands with their expected output, in the
manner of SimGrid's tesh files, run here so the docs cannot go stale.

A transcript is read line by line: ``# ...`` is a comment, ``$ CMD`` a
command (run by sh from the repository's root, with ``mannavisa`` on the
PATH and ``${OUT}`` a fresh directory), the ``> ...`` lines after it its
expected output (stdout and stderr together), and ``! expect return N``
before it its exit status (0 if not given).  Only what must vary between
runs is normalised before comparing: wall times (``<wall>``), the
temporary directory (``${OUT}``) and process ids (``<pid>``).

``python tests/test_examples.py`` rewrites the expected output of every
transcript from a fresh run (check the diff before committing it)."""
from __future__ import annotations

import os
import re
import subprocess
import sys
import tempfile
from dataclasses import dataclass, field
from pathlib import Path

import pytest

import runutil as U

EXAMPLES = U.ROOT / "docs" / "examples"
FILES = sorted(EXAMPLES.glob("*.tesh"))
TIMEOUT_S = 600

# the wall-time row (what the user waited, in parts) and the compile row
# (a first run in a checkout only) vary from run to run
_WALL = re.compile(r"(wall time +)\d+\.\d+ s  = start-up \d+\.\d+ s( \+ compile \d+\.\d+ s)? "
                   r"\+ frames \d+\.\d+ s( \(wall/virtual \d+\.\d+\))? \+ writing \d+\.\d+ s")
_COMPILE = re.compile(r"^ +compile +\d+\.\d+ s  numba, first run only .*\n", re.M)
_PID = re.compile(r"\(pid \d+\)")


@dataclass
class Step:
    cmd: str
    rc: int = 0
    expected: list[str] = field(default_factory=list)
    lineno: int = 0


def parse(path: Path) -> tuple[list[Step], list[str]]:
    """The steps of a transcript, and its text with the output lines
    taken out (the skeleton --update fills in)."""
    steps, skeleton = [], []
    rc = 0
    for i, line in enumerate(path.read_text().splitlines(), 1):
        if line.startswith("> ") or line == ">":
            assert steps, f"{path.name}:{i}: output before any command"
            steps[-1].expected.append(line[2:])
            continue
        skeleton.append(line)
        if line.startswith("! expect return "):
            rc = int(line.split()[-1])
        elif line.startswith("$ "):
            steps.append(Step(line[2:], rc, [], i))
            rc = 0
        else:
            assert not line.strip() or line.startswith("#"), f"{path.name}:{i}: not a transcript line"
    return steps, skeleton


def normalise(text: str, out: Path) -> list[str]:
    text = text.replace(str(out), "${OUT}")
    text = _COMPILE.sub("", text)
    text = _WALL.sub(r"\1<wall>", text)
    text = _PID.sub("(pid <pid>)", text)
    return [ln.rstrip() for ln in text.splitlines()]


def run_step(step: Step, out: Path) -> tuple[int, list[str]]:
    env = U.loopback_env(OUT=str(out))
    env["PATH"] = os.pathsep.join([str(Path(sys.executable).parent), env.get("PATH", "")])
    p = subprocess.run(["sh", "-c", step.cmd], cwd=U.ROOT, env=env, stdin=subprocess.DEVNULL,
                       stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, timeout=TIMEOUT_S)
    return p.returncode, normalise(p.stdout, out)


#: transcripts of several seconds each (a full-size stereo run and report, a
#: bandwidth study, a killed 2-rank job): slow; the default run checks the
#: others (mono, bad-input), the same transcript machinery
SLOW_TRANSCRIPTS = {"stereo", "bandwidth", "killed-rank"}


@pytest.mark.mpi
@pytest.mark.parametrize("path", [pytest.param(p, marks=pytest.mark.slow if p.stem in SLOW_TRANSCRIPTS else (),
                                               id=p.stem) for p in FILES])
def test_transcript(path, tmp_path):
    steps, _ = parse(path)
    assert steps, f"{path.name} holds no command"
    for step in steps:
        rc, got = run_step(step, tmp_path)
        assert (rc, got) == (step.rc, step.expected), (
            f"{path.name}:{step.lineno}: $ {step.cmd}\nexpected exit {step.rc}:\n" + "\n".join(step.expected)
            + f"\ngot exit {rc}:\n" + "\n".join(got))


def test_examples_cover_the_issue():
    """mono, stereo, a two-point bandwidth study, a killed rank."""
    text = "\n".join(p.read_text() for p in FILES)
    for needle in ("configs/mono.toml", "configs/stereo.toml", "study bandwidth", "MANNAVISA_FAULT=kill@"):
        assert needle in text
    assert all(any(s.expected for s in parse(p)[0]) for p in FILES), "a transcript without any output"


def _update():
    for path in FILES:
        steps, skeleton = parse(path)
        with tempfile.TemporaryDirectory() as d:
            out = []
            k = 0
            for line in skeleton:
                out.append(line)
                if line.startswith("$ "):
                    rc, got = run_step(steps[k], Path(d))
                    if rc != steps[k].rc:
                        print(f"{path.name}: $ {steps[k].cmd}: exit {rc}, expected {steps[k].rc}")
                    out += [f"> {g}" if g else ">" for g in got]
                    k += 1
        path.write_text("\n".join(out) + "\n")
        print(f"wrote {path}")


if __name__ == "__main__":
    _update()
