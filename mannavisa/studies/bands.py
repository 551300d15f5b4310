"""The assumed constants' plausible ranges as study points, and the bands
they give a figure (used by ``study paper`` for its predictions and by
``study sensitivity``).

Points: the baseline (every constant at its default), one-at-a-time ends
(each constant at lo and at hi, the others at their defaults), seeded
joint samples (every constant drawn from its range at once: uniform, or
log-uniform where the range spans ten times or more; integers rounded)
and, per figure, the two corners the one-at-a-time ends point to (every
constant at the end that raised, resp. lowered, the figure).  A figure's
band is its range over every point evaluated: the corners hold the
extremes when each constant moves it one way; the joint samples show it
where that is not so.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..config import SCHEMA, model_constants
from ..errors import UserError


@dataclass(frozen=True)
class Constant:
    """An assumed model constant and its plausible range."""
    key: str
    value: float
    lo: float
    hi: float
    integer: bool

    @property
    def log(self) -> bool:
        return self.lo > 0 and self.hi >= 10 * self.lo

    def sample(self, u: float):
        """The value at quantile u in [0, 1) of the range."""
        if self.log:
            v = math.exp(math.log(self.lo) + u * (math.log(self.hi) - math.log(self.lo)))
        else:
            v = self.lo + u * (self.hi - self.lo)
        if self.integer:
            return int(min(max(math.floor(v + 0.5), self.lo), self.hi))
        return float(min(max(v, self.lo), self.hi))

    def text(self, v) -> str:
        """The --set text of value v."""
        return str(int(v)) if self.integer else repr(float(v))


def _parse_range(spec: str) -> tuple[str, float, float]:
    """'section.key=LO..HI' -> (key, lo, hi)."""
    where = f"--range {spec}"
    key, sep, rng = spec.partition("=")
    lo, sep2, hi = rng.partition("..")
    key = key.strip()
    if not sep or not sep2:
        raise UserError(f"{where}: expected section.key=LO..HI")
    try:
        return key, float(lo), float(hi)
    except ValueError:
        raise UserError(f"{where}: LO and HI must be numbers") from None


def _get(cfg: dict, key: str):
    sec, name = key.split(".")
    return cfg[sec][name]


def assumed(only=(), ranges=(), timing: bool = True, cfg: dict | None = None) -> list[Constant]:
    """The assumed constants (of the timing model, unless timing=False), in
    registry order; only: restrict to these keys; ranges: 'key=LO..HI'
    texts replacing a constant's plausible range; cfg: leave out the
    constants of a what-if architecture cfg does not use (Prov.applies)
    unless named in only.  Bad input is a
    UserError naming it: an unknown or not-assumed constant, LO > HI, or a
    range the key's schema refuses."""
    rows = {r["key"]: r for r in model_constants()}
    table = {k: r for k, r in rows.items()
             if r["provenance"] == "assumed" and r["config_key"] and (r["timing"] or not timing)}

    def known(key: str, where: str):
        if key not in table:
            if key in rows:
                why = ("it is not a config key" if not rows[key]["config_key"] else
                       f"its provenance is {rows[key]['provenance']}" if rows[key]["provenance"] != "assumed"
                       else "it enters no virtual-time figure")
                raise UserError(f"{where}: '{key}' is not a constant this study can sweep ({why})")
            raise UserError(f"{where}: unknown constant '{key}' (the assumed ones: "
                            f"`mannavisa study constants`)")

    over = {}
    for spec in ranges:
        key, lo, hi = _parse_range(spec)
        known(key, f"--range {spec}")
        if lo > hi:
            raise UserError(f"--range {spec}: lo {lo:g} > hi {hi:g}")
        sk = SCHEMA[key]
        for v in (lo, hi):
            val = int(v) if sk.kind == "int" else v
            if sk.kind == "int" and val != v:
                raise UserError(f"--range {spec}: {key} takes integers, got {v:g}")
            if sk.check is not None and (msg := sk.check(val)):
                raise UserError(f"--range {spec}: {key}: {msg}")
        over[key] = (lo, hi)
    for key in only:
        known(key, f"--constant {key}")
    def used(r) -> bool:
        return cfg is None or all(_get(cfg, k) == v for k, v in r.get("applies", ()))
    keys = [k for k in table if ((k in only) if only else used(table[k]))]
    out = []
    for k in keys:
        r = table[k]
        lo, hi = over.get(k, (r["lo"], r["hi"]))
        integer = SCHEMA[k].kind == "int"
        cast = int if integer else float
        out.append(Constant(k, cast(r["value"]), cast(lo), cast(hi), integer))
    return out


# --- points: (kind, label, {key: value}) ------------------------------------------

def baseline_point():
    return ("baseline", "defaults", {})


def oat_points(consts: list[Constant]) -> list[tuple]:
    """Each constant at lo and at hi, the others at their defaults (an end
    equal to the default is the baseline itself and not run again)."""
    out = []
    for c in consts:
        for end, v in (("lo", c.lo), ("hi", c.hi)):
            if v != c.value:
                out.append(("oat", f"{c.key}={end}", {c.key: v}))
    return out


def joint_points(consts: list[Constant], n: int, seed: int) -> list[tuple]:
    """n joint samples, deterministic for (constants, n, seed)."""
    if n < 0:
        raise UserError(f"--samples: must be >= 0, got {n}")
    rng = np.random.default_rng(seed)
    u = rng.random((n, len(consts)))
    return [("joint", f"sample {i}", {c.key: c.sample(u[i, j]) for j, c in enumerate(consts)})
            for i in range(n)]


def _value(row: dict, c: Constant):
    return row.get(c.key, c.value)


def oat_effect(rows: list[dict], c: Constant, figure: str) -> tuple:
    """(figure at lo, figure at hi) from the one-at-a-time rows and the
    baseline; None where that point failed."""
    base = next((r for r in rows if r["kind"] == "baseline"), None)
    got = {}
    for end, v in (("lo", c.lo), ("hi", c.hi)):
        if v == c.value:
            src = base
        else:
            src = next((r for r in rows if r["kind"] == "oat" and r["label"] == f"{c.key}={end}"), None)
        f = None if src is None else src.get(figure)
        got[end] = f if isinstance(f, (int, float)) and math.isfinite(f) else None
    return got["lo"], got["hi"]


def corner_points(consts: list[Constant], rows: list[dict], figure: str) -> list[tuple]:
    """The two corners the one-at-a-time ends point to for `figure`: every
    constant at the end that raised it (max) and at the one that lowered it
    (min); a constant that did not move it stays at its default."""
    hi_pt, lo_pt = {}, {}
    for c in consts:
        flo, fhi = oat_effect(rows, c, figure)
        if flo is None or fhi is None or flo == fhi:
            continue
        up, down = (c.hi, c.lo) if fhi > flo else (c.lo, c.hi)
        if up != c.value:
            hi_pt[c.key] = up
        if down != c.value:
            lo_pt[c.key] = down
    return [("corner", f"{figure} max", hi_pt), ("corner", f"{figure} min", lo_pt)]


def band(rows: list[dict], figure: str) -> tuple:
    """(lo, hi) of `figure` over every row that has it."""
    vals = [r[figure] for r in rows if isinstance(r.get(figure), (int, float)) and math.isfinite(r[figure])]
    return (min(vals), max(vals)) if vals else (None, None)


def tornado(rows: list[dict], consts: list[Constant], figure: str) -> list[dict]:
    """Per constant: its ends, the figure there and the swing |f(hi) -
    f(lo)|, largest swing first (ties by registry order)."""
    out = []
    for i, c in enumerate(consts):
        flo, fhi = oat_effect(rows, c, figure)
        swing = abs(fhi - flo) if flo is not None and fhi is not None else 0.0
        out.append({"key": c.key, "lo": c.lo, "hi": c.hi, "value": c.value, "figure_lo": flo,
                    "figure_hi": fhi, "swing": swing, "_i": i})
    out.sort(key=lambda d: (-d["swing"], d["_i"]))
    for d in out:
        del d["_i"]
    return out


def overrides(point: dict, consts: list[Constant]) -> list[str]:
    """--set texts of a point's values."""
    by = {c.key: c for c in consts}
    return [f"{k}={by[k].text(v)}" for k, v in point.items()]


def sequential_band(consts: list[Constant], figure: str, evaluate) -> tuple:
    """`figure`'s band over the constants' ranges, evaluated in this
    process: evaluate(point) -> value for the baseline, the one-at-a-time
    ends and the two corners they point to."""
    rows = []
    for kind, label, point in [baseline_point()] + oat_points(consts):
        rows.append({"kind": kind, "label": label, figure: evaluate(point)})
    for kind, label, point in corner_points(consts, rows, figure):
        rows.append({"kind": kind, "label": label, figure: evaluate(point)})
    return band(rows, figure)
