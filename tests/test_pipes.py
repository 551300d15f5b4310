"""Quiet pipes: a command whose output pipe closes early (`mannavisa keys
| head -1`) ends quietly, as command-line tools do: nothing on stderr, no
BrokenPipeError traceback, exit status 141 (128 + SIGPIPE) or 0 when the
output went out before the pipe closed.  The reader here closes the pipe
before reading anything (the command's first write must fail) or after its
first line (the race a `head -1` makes), several times per command."""
from __future__ import annotations

import subprocess
import sys

import pytest

import runutil as U
from mannavisa.cli import EXIT_PIPE

TIMEOUT = 300
COMMANDS = [
    ["keys"], ["keys", "--markdown"], ["keys", "camera"],
    ["study", "constants"], ["study", "constants", "--json"], ["study", "constants", "--markdown"],
    ["--help"], ["run", "--help"], ["study", "bandwidth", "--help"], ["--version"],
]


def _closed_early(argv, read_line: bool, cwd=None):
    p = subprocess.Popen([sys.executable, "-m", "mannavisa.cli", *argv], stdout=subprocess.PIPE,
                         stderr=subprocess.PIPE, cwd=cwd)
    if read_line:
        p.stdout.readline()
    p.stdout.close()                  # the reader goes away
    err = p.stderr.read().decode()
    rc = p.wait(timeout=TIMEOUT)
    p.stderr.close()
    return rc, err


#: the default run closes the pipe on one command of each kind (keys, a
#: study's text, argparse's help); the variants are slow
SLOW_COMMANDS = (["keys", "--markdown"], ["study", "constants", "--json"], ["study", "constants", "--markdown"],
                 ["run", "--help"], ["study", "bandwidth", "--help"], ["--version"])


@pytest.mark.parametrize("argv", [pytest.param(a, marks=pytest.mark.slow if a in SLOW_COMMANDS else (),
                                               id=" ".join(a)) for a in COMMANDS])
def test_closed_pipe_is_quiet(argv):
    # closed before the first write: the write must fail, quietly (argparse's
    # --help and --version swallow the failed write themselves and exit 0)
    rc, err = _closed_early(argv, read_line=False)
    want = 0 if any(a in ("--help", "--version") for a in argv) else EXIT_PIPE
    assert (rc, err) == (want, ""), (argv, rc, err)


@pytest.mark.slow
@pytest.mark.parametrize("argv", [["keys"], ["study", "constants", "--json"]], ids=" ".join)
def test_closed_pipe_is_quiet_every_time(argv):
    """The issue's `mannavisa keys | head -1` (a traceback 4 times in 10),
    20 times each way."""
    for i in range(20):
        rc, err = _closed_early(argv, read_line=False)
        assert (rc, err) == (EXIT_PIPE, ""), (argv, i, rc, err)
        rc, err = _closed_early(argv, read_line=True)
        assert rc in (0, EXIT_PIPE) and err == "", (argv, i, rc, err)


def test_closed_pipe_after_a_render_is_quiet(tmp_path):
    """A command that works first, then prints its summary (stdout) and
    notes (stderr, still open): only the summary is lost."""
    for i in range(2):
        rc, err = _closed_early(["render", "--out", str(tmp_path / f"o{i}"), *U.sets("display.width=32",
                                                                                  "display.height=24")],
                                read_line=False)
        assert rc == EXIT_PIPE and "Traceback" not in err and "BrokenPipe" not in err, err
        assert (tmp_path / f"o{i}" / "stats.json").is_file()
