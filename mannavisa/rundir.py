"""Output directory policy: created if missing; an existing run is never
silently mixed with a new one (refuse unless --force, which clears it)."""
from __future__ import annotations

import shutil
from pathlib import Path

from .errors import UserError

MARK = (".png", ".json", ".csv", ".toml", ".html")     # .html: report.html of an earlier run


def prepare_out(path, force: bool = False) -> Path:
    p = Path(path)
    if p.exists() and not p.is_dir():
        raise UserError(f"--out {path}: exists and is not a directory")
    if p.is_dir():
        old = [q for q in p.iterdir() if q.suffix in MARK or (q.name.startswith(".") and q.suffix == ".tmp")]
        if old and not force:
            raise UserError(f"--out {path}: holds an earlier run ({old[0].name}, ...); "
                            f"use --force to replace it or choose another directory")
        if old and force:
            for q in p.iterdir():
                # results, and temporaries an interrupted atomic write left
                if q.is_file() and (q.suffix in MARK or (q.name.startswith(".") and q.suffix == ".tmp")):
                    q.unlink()
                elif q.is_dir() and q.name.startswith("frame"):
                    shutil.rmtree(q)
    p.mkdir(parents=True, exist_ok=True)
    return p
