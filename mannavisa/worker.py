"""Entry point of each MPI rank: `python -m mannavisa.worker CONFIG ...`
(started by `mannavisa run`, or by a user's own mpiexec/srun)."""
from __future__ import annotations

import sys

from .cli import build_parser, cmd_run_worker
from .progress import announce_compiles


def main(argv=None) -> int:
    announce_compiles()
    ap = build_parser()
    args = ap.parse_args(["run", *(sys.argv[1:] if argv is None else argv)])
    return cmd_run_worker(args)


if __name__ == "__main__":
    sys.exit(main())
