"""One MPI rank of a distributed run: `python -m mannavisa.worker CONFIG
--out DIR ...`, started N times by `mannavisa run` or by a user's own
mpiexec/srun.  It takes what `mannavisa run` takes, checks it the same
way (an earlier run in --out needs --force; exit 2 and one line), and
says in one line why a launcher option does not apply."""
from __future__ import annotations

import argparse
import sys

from network.errors import TransportError

from .cli import cmd_run_worker, run_options
from .errors import user_message
from .progress import announce_compiles


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(
        prog="python -m mannavisa.worker",
        description="One rank of a distributed MANNA + VISA run (the processes `mannavisa run` starts). "
                    "Start a job with your own launcher: mpiexec -n N python -m mannavisa.worker CONFIG "
                    "--out DIR.  Rank 0 checks --out as `mannavisa run` does, writes stats.json and "
                    "config.toml and prints the summary.")
    run_options(ap, worker=True)
    return ap


def main(argv=None) -> int:
    announce_compiles()
    args = build_parser().parse_args(sys.argv[1:] if argv is None else argv)
    try:
        return cmd_run_worker(args)
    except TransportError as e:        # e.g. srun's tasks not joined by MPI: before any rank works
        print(f"mannavisa: error: {user_message(e)}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
