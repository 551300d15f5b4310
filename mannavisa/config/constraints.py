"""The value constraints of the config's keys: check(value) -> error text or
None, with .text for the key tables (between, one_of, ...); REQUIRED, the
default of a key that must be given; the built-in mesh names."""
from __future__ import annotations

import datetime
import difflib
from pathlib import Path
from typing import Any, Callable, Iterable

class _Required:
    def __repr__(self) -> str:
        return "REQUIRED"

REQUIRED: Any = _Required()  # default of a key that must be given

class _Bad(Exception):
    """A value fails its key's type or constraint (message without key)."""


# --- constraints: check(value) -> error text or None; .text for help -------

def _fmt(v: Any) -> str:
    """Short one-line rendering of a value for messages."""
    if isinstance(v, bool):
        s = "true" if v else "false"
    elif isinstance(v, int):
        s = str(v) if v.bit_length() < 256 else f"<{v.bit_length()}-bit integer>"
    elif isinstance(v, float):
        s = repr(v)
    elif isinstance(v, str):
        s = repr(v)
    elif isinstance(v, (list, tuple)):
        s = "[" + ", ".join(_fmt(x) for x in v[:17]) + (", ...]" if len(v) > 17 else "]")
    elif isinstance(v, dict):
        s = "{" + ", ".join(f"{k} = {_fmt(x)}" for k, x in list(v.items())[:8]) + "}"
    elif v is None:
        s = "None"
    else:
        s = str(v)
    return s if len(s) <= 80 else s[:77] + "..."


def _describe(v: Any) -> str:
    """'string 'abc'', 'boolean true', ... for type errors."""
    if isinstance(v, bool):
        kind = "boolean"
    elif isinstance(v, int):
        kind = "integer"
    elif isinstance(v, float):
        kind = "float"
    elif isinstance(v, str):
        kind = "string"
    elif isinstance(v, (list, tuple)):
        kind = "array"
    elif isinstance(v, dict):
        kind = "table"
    elif isinstance(v, (datetime.date, datetime.time)):
        kind = "date/time"
    elif v is None:
        return "nothing (None)"
    else:
        kind = type(v).__name__
    return f"{kind} {_fmt(v)}"


def _check(ok: Callable[[Any], bool], text: str) -> Callable[[Any], str | None]:
    def check(v: Any) -> str | None:
        return None if ok(v) else f"{text}, got {_fmt(v)}"
    check.text = text  # type: ignore[attr-defined]
    return check


def between(lo, hi):
    return _check(lambda v: lo <= v <= hi, f"must be between {lo} and {hi}")


def strictly_between(lo, hi):
    return _check(lambda v: lo < v < hi, f"must be strictly between {lo} and {hi}")


def ge_lt(lo, hi):
    return _check(lambda v: lo <= v < hi, f"must be >= {lo} and < {hi}")


def gt(lo):
    return _check(lambda v: v > lo, f"must be > {lo}")


def ge(lo):
    return _check(lambda v: v >= lo, f"must be >= {lo}")


def each(inner):
    """Apply a scalar constraint to every component of a vector."""
    return _check(lambda v: all(inner(x) is None for x in v),
                  "each component " + inner.text)


nonzero = _check(lambda v: any(x != 0.0 for x in v), "must not be the zero vector")


def _suggest(word: str, choices: Iterable[str]) -> str:
    m = difflib.get_close_matches(word, list(choices), n=1, cutoff=0.6)
    return f"; did you mean '{m[0]}'?" if m else ""


def one_of(*choices: str):
    def check(v: str) -> str | None:
        if v in choices:
            return None
        return f"must be one of {', '.join(choices)}, got {_fmt(v)}" + _suggest(v, choices)
    check.text = "one of " + "|".join(choices)  # type: ignore[attr-defined]
    return check


def one_of_int(*choices: int):
    def check(v: int) -> str | None:
        return None if v in choices else f"must be one of {', '.join(map(str, choices))}, got {_fmt(v)}"
    check.text = "one of " + "|".join(map(str, choices))  # type: ignore[attr-defined]
    return check


def at_most(n: int):
    def check(v: list) -> str | None:
        return None if len(v) <= n else f"at most {n} entries allowed, got {len(v)}"
    check.text = f"at most {n} entries"  # type: ignore[attr-defined]
    return check


BUILTIN_MESHES = ("sphere", "torus", "spheres")
MESH_SUFFIXES = (".obj", ".ply")


def _mesh_check(v: str) -> str | None:
    if v in BUILTIN_MESHES or Path(v).suffix.lower() in MESH_SUFFIXES:
        return None
    return (f"must be one of {', '.join(BUILTIN_MESHES)} or a .obj/.ply path, "
            f"got {_fmt(v)}" + _suggest(v, BUILTIN_MESHES))


_mesh_check.text = "sphere|torus|spheres or a .obj/.ply path"  # type: ignore[attr-defined]


