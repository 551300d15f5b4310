"""The assumed constants' priors and plausible ranges as study points,
and the bands they give a figure (used by ``study paper`` for its
predictions, ``study sensitivity`` and ``study validate``).

Points: the baseline (every constant at its default), one-at-a-time ends
(each constant at lo and at hi, the others at their defaults), seeded
joint samples (every constant drawn from its prior at once: Constant.sample,
the prior's inverse CDF; docs/models.md says which prior and why) and,
per figure, the two corners the one-at-a-time ends point to (every
constant at the end that raised, resp. lowered, the figure).  A figure's
band is the 5-95 % quantile range of its joint samples
(``quantile_band``); the corner envelope (``band`` over every point) is
reported beside it: it is where the figure can go, the band is where the
priors put it.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..config import SCHEMA, model_constants
from ..errors import UserError
from .assumptions import ASSUMPTIONS, rows as assumption_rows


PRIORS = ("uniform", "log-uniform", "triangular", "log-triangular", "levels")


def _tri(u: float, a: float, c: float, b: float) -> float:
    """Inverse CDF of the triangular distribution on [a, b] peaking at c."""
    if b <= a:
        return a
    f = (c - a) / (b - a)
    if u < f:
        return a + math.sqrt(u * (b - a) * (c - a))
    return b - math.sqrt((1 - u) * (b - a) * (b - c))


@dataclass(frozen=True)
class Constant:
    """An assumed model constant, its plausible range and its prior.
    prior: one of PRIORS (mode: the triangular peak; levels: ((value,
    weight), ...)).  An integer constant draws from the prior over
    [lo - 0.5, hi + 0.5] and rounds: each integer weighs the prior's mass
    within +-0.5 of it.  sets: value -> --set texts (a study assumption,
    studies.assumptions; None: the key itself)."""
    key: str
    value: float
    lo: float
    hi: float
    integer: bool
    prior: str = "uniform"
    mode: float | None = None
    levels: tuple = ()
    sets: object = None

    @property
    def log(self) -> bool:
        return self.prior in ("log-uniform", "log-triangular")

    def sample(self, u: float):
        """The value at quantile u in [0, 1) of the prior."""
        if self.prior == "levels":
            w = np.array([x[1] for x in self.levels], float)
            k = int(np.searchsorted(np.cumsum(w) / w.sum(), u, side="right"))
            v = self.levels[min(k, len(self.levels) - 1)][0]
            return int(v) if self.integer else float(v)
        lo, hi = (self.lo - 0.5, self.hi + 0.5) if self.integer else (self.lo, self.hi)
        mode = self.value if self.mode is None else self.mode
        if self.log:
            lo = max(lo, self.lo * 0.5) if self.integer else lo
            la, lb = math.log(lo), math.log(hi)
            if self.prior == "log-uniform":
                v = math.exp(la + u * (lb - la))
            else:
                v = math.exp(_tri(u, la, min(max(math.log(mode), la), lb), lb))
        elif self.prior == "triangular":
            v = _tri(u, lo, min(max(mode, lo), hi), hi)
        else:
            v = lo + u * (hi - lo)
        if self.integer:
            return int(min(max(math.floor(v + 0.5), self.lo), self.hi))
        return float(min(max(v, self.lo), self.hi))

    def text(self, v) -> str:
        """The --set text of value v."""
        return str(int(v)) if self.integer else repr(float(v))

    def set_texts(self, v) -> list[str]:
        """The --set texts that put the constant at v."""
        if self.sets is not None:
            return list(self.sets(v))
        return [f"{self.key}={self.text(v)}"]


def wilson(k: int, n: int, z: float = 1.959964) -> tuple:
    """Wilson score interval (95 %) of a share k / n; (None, None) for n = 0."""
    if n <= 0:
        return (None, None)
    p = k / n
    d = 1 + z * z / n
    c = (p + z * z / (2 * n)) / d
    h = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / d
    return (max(0.0, c - h), min(1.0, c + h))


def quantile_band(values, q=(0.05, 0.95)) -> tuple:
    """The (5 %, 95 %) quantiles of the finite values; (None, None) if none."""
    v = np.asarray([x for x in values if isinstance(x, (int, float)) and math.isfinite(x)], float)
    if not v.size:
        return (None, None)
    lo, hi = np.quantile(v, q)
    return (float(lo), float(hi))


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
    rows = {r["key"]: r for r in model_constants() + assumption_rows()}
    table = {k: r for k, r in rows.items()
             if r["provenance"] == "assumed" and (r["config_key"] or r.get("study"))
             and (r["timing"] or not timing)}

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
        sk = SCHEMA.get(key)
        is_int = ASSUMPTIONS[key].integer if key in ASSUMPTIONS else sk.kind == "int"
        for v in (lo, hi):
            val = int(v) if is_int else v
            if is_int and val != v:
                raise UserError(f"--range {spec}: {key} takes integers, got {v:g}")
            if sk is not None and sk.check is not None and (msg := sk.check(val)):
                raise UserError(f"--range {spec}: {key}: {msg}")
            if sk is None and not val > 0:
                raise UserError(f"--range {spec}: {key}: must be > 0, got {v:g}")
        over[key] = (lo, hi)
    for key in only:
        known(key, f"--constant {key}")
    def used(r) -> bool:
        if r.get("study"):
            return cfg is None or ASSUMPTIONS[r["key"]].applies(cfg)
        return cfg is None or all(_get(cfg, k) == v for k, v in r.get("applies", ()))
    keys = [k for k in table if ((k in only) if only else used(table[k]))]
    out = []
    for k in keys:
        r = table[k]
        lo, hi = over.get(k, (r["lo"], r["hi"]))
        if k in ASSUMPTIONS:
            a = ASSUMPTIONS[k]
            integer, sets = a.integer, a.sets
        else:
            integer, sets = SCHEMA[k].kind == "int", None
        cast = int if integer else float
        levels = tuple((cast(v), w) for v, w in r["levels"] if lo <= v <= hi)
        out.append(Constant(k, cast(r["value"]), cast(lo), cast(hi), integer, r["prior"],
                            None if r["mode"] is None else float(r["mode"]), levels, sets))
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
    return [t for k, v in point.items() for t in by[k].set_texts(v)]


