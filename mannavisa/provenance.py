"""Where an output came from: the emulator's version, the git commit of
the code when it runs from a git checkout, and the resolved config.
Every stats.json holds ``provenance()``; every CSV row ``csv_fields()``."""
from __future__ import annotations

import functools
import json
import subprocess
from pathlib import Path

from . import __version__

#: the checkout the package runs from (when it is one)
ROOT = Path(__file__).resolve().parents[1]


@functools.lru_cache(maxsize=1)
def git_commit() -> tuple[str, bool] | None:
    """(commit, modified: tracked files differ from it) of the checkout
    the code runs from; None when it is not a git checkout (an installed
    wheel) or git is not at hand."""
    if not (ROOT / ".git").exists():
        return None
    try:
        top = subprocess.run(["git", "-C", str(ROOT), "rev-parse", "--show-toplevel", "HEAD"],
                             capture_output=True, text=True, timeout=10)
        if top.returncode != 0:
            return None
        where, commit = top.stdout.split()
        if Path(where).resolve() != ROOT:
            return None
        st = subprocess.run(["git", "-C", str(ROOT), "status", "--porcelain", "--untracked-files=no"],
                            capture_output=True, text=True, timeout=10)
        return commit, bool(st.stdout.strip()) if st.returncode == 0 else False
    except (OSError, subprocess.SubprocessError, ValueError):
        return None


def version_line() -> str:
    """'mannavisa 0.1.0 (commit abc1234)', for --version."""
    g = git_commit()
    if g is None:
        return f"mannavisa {__version__}"
    return f"mannavisa {__version__} (commit {g[0][:12]}{', modified' if g[1] else ''})"


def provenance(cfg: dict, config_file=None, overrides=()) -> dict:
    """The provenance record of an output: version, commit (None outside
    a git checkout), whether the checkout had changes, the config file and
    --set overrides given, and the resolved config (what ran)."""
    g = git_commit()
    return {"mannavisa": __version__, "commit": g[0] if g else None,
            "modified": g[1] if g else None,
            "config_file": None if config_file is None else str(config_file),
            "overrides": [str(o) for o in overrides], "config": cfg}


#: provenance columns every CSV ends with
CSV_COLUMNS = ("mannavisa", "commit", "config")


def csv_fields(cfg: dict | None) -> dict:
    """The provenance cells of a CSV row: version, commit and the row's
    resolved config as one line of JSON ('' for a point that has none)."""
    g = git_commit()
    return {"mannavisa": __version__, "commit": (g[0] + ("+modified" if g[1] else "")) if g else "",
            "config": json.dumps(cfg, separators=(",", ":")) if cfg is not None else ""}
