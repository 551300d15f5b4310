"""``mannavisa study validate [--json] [--samples N] [--tolerance T]
[--seed S]``: held-out prediction of the paper's figures (docs/validation.md).

Validation as architects practise it: calibrate the unknowns on some
measurements, predict the others, report the error.  Every assumed
constant (docs/models.md, ``study constants``) is drawn from its prior,
N seeded joint samples at once, and at each sample every validation
figure below is measured by running the models (timing only, the
sensitivity study's machinery and process pool).  Then, for each figure
in turn, held out: keep the samples whose OTHER figures lie within the
tolerance of the paper's (rejection sampling: the kept samples are draws
from the prior conditioned on the other figures), and predict the held-out
figure from the kept samples: the median, the 5-95 % band, and the error
log(prediction / paper).  The summary error is the median of |log ratio|
over the held-out point figures.

Calibrations released: ``visa.t_pixel`` was derived from the 0.1 ms FCM
figure (studies.assumptions.t_pixel_for); here it gets a prior of its own,
so that the FCM figure can be held out and predicted from the others.
The 96-byte parameter set stays derived from the 520 K (visa.paramset:
three layouts, not a range), so the 520 K's held-out error tests the rest
of the chain only (the nodes, MANNA's costs, the network).

Figures (FIGURES): a "point" figure is within tolerance T when |f / paper
- 1| <= T; a "lower" bound ("more than") when f >= paper (1 - T); an
"upper" bound ("in real time") when f <= paper (1 + T).
"""
from __future__ import annotations

import math
import time

import numpy as np

from manna.costmodel import MannaCost

from ..config import load_config
from ..errors import UserError
from ..provenance import provenance
from . import bands
from .assumptions import ASSUMPTIONS, fcm_entries
from .paper import (FB_LARGE_SETS, MONO_SETS, PAPER_FIGURES, PAPER_RM_ENTRIES, _configs_dir, render_packed,
                    run_figures, visa_rates)
from .pool import make_pool, run_points
from .sensitivity import _scene, scene_sets

#: validation figure -> (label, the PAPER_FIGURES entry, kind, unit)
FIGURES = {
    "polygons_per_s": ("overall throughput, 8 nodes -> 1 VISA at 50 MB/s", "polygons_per_s", "point",
                       "polygons/s"),
    "visa_max": ("VISA alone, 15-pixel polygons", "visa_max", "point", "polygons/s"),
    "visa_more_than_2m": ("VISA alone, 15-pixel polygons: more than 2 M", "visa_more_than", "lower",
                          "polygons/s"),
    "visa_pixels": ("VISA alone, pixels/s at the same 15-pixel polygons", "visa_pixels", "point",
                    "pixels/s"),
    "fb_pixels_per_s": ("frame-buffer writes, large polygons", "fb_pixels_per_s", "point", "pixels/s"),
    "fcm_init_ms": ("Z-filter init per frame", "fcm_init_ms", "point", "ms"),
    "rm_update_frames": ("one node's RM update / frame time", "rm_realtime", "upper", "frames"),
}
#: the measured quantity each figure reads (two figures read the VISA rate)
SOURCE = {"visa_more_than_2m": "visa_max"}
#: the released calibration: t_pixel's own prior (clocks 30..70 MHz)
T_PIXEL = bands.Constant("visa.t_pixel", 20e-9, 1 / 70e6, 1 / 30e6, False, "log-uniform")
DEFAULT_SAMPLES, DEFAULT_TOLERANCE = 1024, 0.2
#: the run-based figures' scenes (the paper study's: configs/mono.toml with
#: 14-px triangles for the 520 K, the default 15-px sphere for VISA alone,
#: the close-up sphere for the frame buffer)
_MONO = str(_configs_dir() / "mono.toml")
_FIT = ["camera.fit=off"]


def constants(priors=()) -> list[bands.Constant]:
    """The constants the study draws: every assumed one the figures'
    configs use, study.fcm_display without its t_pixel derivation, and
    t_pixel released.  priors: 'KEY=KIND' texts replacing a constant's
    prior (KIND one of uniform, log-uniform, triangular, log-triangular);
    a bad one is a UserError."""
    base = load_config(_MONO, _FIT + MONO_SETS)
    out = []
    for c in bands.assumed(cfg=base):
        if c.key == "study.fcm_display":
            c = bands.Constant(c.key, c.value, c.lo, c.hi, c.integer, c.prior, c.mode, c.levels,
                               lambda v: [])
        out.append(c)
    out.append(T_PIXEL)
    by = {c.key: i for i, c in enumerate(out)}
    for spec in priors:
        key, sep, kind = spec.partition("=")
        key, kind = key.strip(), kind.strip()
        if not sep:
            raise UserError(f"--prior {spec}: expected SECTION.KEY=KIND")
        if key not in by:
            raise UserError(f"--prior {spec}: unknown constant '{key}' (the assumed ones: "
                            f"`mannavisa study constants`)")
        kinds = [p for p in bands.PRIORS if p != "levels"]
        if kind not in kinds:
            raise UserError(f"--prior {spec}: the prior must be one of {', '.join(kinds)}, got {kind!r}")
        c = out[by[key]]
        if kind.startswith("log") and c.lo <= 0:
            raise UserError(f"--prior {spec}: a log prior needs lo > 0 ({key}: lo {c.lo:g})")
        out[by[key]] = bands.Constant(c.key, c.value, c.lo, c.hi, c.integer, kind, c.mode, (), c.sets)
    return out


def point_figures(sets: list[str]) -> dict:
    """The run-based figures at one point (timing only): the 520 K run, the
    15-px VISA alone, the frame buffer's large polygons.  Never raises: a
    failure is the row's error."""
    row = {}
    try:
        scene = scene_sets(sets)
        mono = _FIT + MONO_SETS
        cfg = load_config(_MONO, mono + list(sets))
        mesh, _ = _scene(_MONO, mono + scene)
        row["polygons_per_s"] = float(run_figures(cfg, 1, shade=False, mesh=mesh)["polygons_per_s"])
        timing = [t for t in sets if not t.startswith("scene.") and not t.startswith("system.")]
        _, packed = _scene(None, _FIT + scene)
        v = visa_rates(render_packed(load_config(None, _FIT + scene + timing), packed))
        row["visa_max"], row["visa_pixels"] = float(v["polygons_per_s"]), float(v["pixels_per_s"])
        _, fbp = _scene(None, _FIT + FB_LARGE_SETS)
        f = visa_rates(render_packed(load_config(None, _FIT + FB_LARGE_SETS + timing), fbp))
        row["fb_pixels_per_s"] = float(f["pixels_per_s"])
        row["error"] = ""
    except BaseException as e:      # a failed point is data
        if isinstance(e, KeyboardInterrupt):
            raise
        row["error"] = f"{type(e).__name__}: {e}"
    return row


def closed_form(values: dict) -> dict:
    """The figures the models give in closed form of the constants: the
    Z-filter's FCM segment (visa.zfilter) at t_pixel, and one node's RM
    update (manna.costmodel, one light, 32,400 entries) per frame time."""
    cfg = load_config(None, [f"{k}={v!r}" for k, v in values.items() if k.startswith("manna.")])
    rm_s = MannaCost(cfg).rm_seconds(PAPER_RM_ENTRIES, 1)
    return {"fcm_init_ms": fcm_entries(int(values["study.fcm_display"])) * values["visa.t_pixel"] * 1e3,
            "rm_update_frames": rm_s / values["study.frame_time"], "rm_update_s": rm_s}


def _ok(kind: str, f, paper: float, tol: float) -> bool:
    if f is None or not math.isfinite(f):
        return False
    if kind == "point":
        return abs(f / paper - 1) <= tol
    if kind == "lower":
        return f >= paper * (1 - tol)
    return f <= paper * (1 + tol)


def _satisfies(kind: str, f: float, paper: float) -> bool:
    return f > paper if kind == "lower" else f <= paper


def shifts(samples: list[dict], keep, keys) -> list[dict]:
    """What the calibration taught: per constant, its median over the kept
    samples against its median over all; shift: where the kept median sits
    among all the samples, as a quantile less 0.5 (scale-free, so that a
    clock and a FIFO depth compare), largest first."""
    out = []
    for k in keys:
        allv = np.array([float(s[k]) for s in samples])
        kept = allv[keep]
        if not kept.size:
            continue
        a, b = float(np.median(allv)), float(np.median(kept))
        q = float(np.mean(allv < b) + 0.5 * np.mean(allv == b))
        out.append({"key": k, "prior_median": a, "kept_median": b, "shift": q - 0.5})
    out.sort(key=lambda d: -abs(d["shift"]))
    return out


def held_out(samples: list[dict], tol: float, keys=()) -> list[dict]:
    """Per figure that any constant moves: held out, the kept samples,
    its prediction, band and error (see the module doc); keys: the
    constants, whose shifts under the calibration each row reports."""
    out = []
    paper = {k: PAPER_FIGURES[f[1]][0] for k, f in FIGURES.items()}
    ok = {k: np.array([_ok(FIGURES[k][2], s.get(SOURCE.get(k, k)), paper[k], tol) for s in samples])
          for k in FIGURES}
    for k, (label, pname, kind, unit) in FIGURES.items():
        src = SOURCE.get(k, k)
        allv = np.array([s.get(src, math.nan) for s in samples], float)
        fin = allv[np.isfinite(allv)]
        if fin.size == 0 or np.all(fin == fin[0]):
            continue                        # no assumed constant moves it: nothing to hold out
        keep = np.ones(len(samples), bool)
        for j in FIGURES:
            if j != k and SOURCE.get(j, j) != src:
                keep &= ok[j]
        kept = allv[keep & np.isfinite(allv)]
        moved = shifts(samples, keep & np.isfinite(allv), keys)[:4] if keys else []
        r = {"figure": k, "label": label, "kind": kind, "unit": unit, "paper": paper[k],
             "paper_source": PAPER_FIGURES[pname][1], "paper_words": PAPER_FIGURES[pname][2],
             "calibrated_on": [j for j in FIGURES if j != k and SOURCE.get(j, j) != src],
             "kept": int(kept.size), "samples": len(samples),
             "prior_band": list(bands.quantile_band(fin)), "prior_median": float(np.median(fin)),
             "shifts": moved}
        if kept.size:
            pred = float(np.median(kept))
            lo, hi = bands.quantile_band(kept)
            r.update(prediction=pred, band=[lo, hi], log_ratio=math.log(pred / paper[k]))
            if kind != "point":
                n_ok = int(sum(_satisfies(kind, x, paper[k]) for x in kept))
                r["holds_share"] = n_ok / kept.size
                r["holds_ci"] = list(bands.wilson(n_ok, int(kept.size)))
                r["error"] = 0.0 if _satisfies(kind, pred, paper[k]) else abs(r["log_ratio"])
            else:
                r["error"] = abs(r["log_ratio"])
        else:
            r.update(prediction=None, band=[None, None], log_ratio=None, error=None)
        out.append(r)
    return out


def summary_error(rows: list[dict]):
    """Median |log(prediction / paper)| over the held-out point figures."""
    e = [r["error"] for r in rows if r["kind"] == "point" and r["error"] is not None]
    return float(np.median(e)) if e else None


def validate_study(samples: int = DEFAULT_SAMPLES, tolerance: float = DEFAULT_TOLERANCE, seed: int = 0,
                   jobs: int = 2, priors=(), progress: bool = False) -> dict:
    if samples < 1:
        raise UserError(f"--samples: must be at least 1, got {samples}")
    if not (tolerance > 0) or not math.isfinite(tolerance):
        raise UserError(f"--tolerance: must be > 0, got {tolerance:g}")
    if jobs < 1:
        raise UserError(f"--jobs: must be at least 1, got {jobs}")
    consts = constants(priors)
    t0 = time.perf_counter()
    points = bands.joint_points(consts, samples, seed)
    args = [(bands.overrides(p, consts),) for _, _, p in points]
    pool = make_pool(jobs) if jobs > 1 and samples > 1 else None
    try:
        runs = run_points(point_figures, args, jobs, progress, desc="validate", pool=pool,
                          failed=lambda i, e: {"error": f"{type(e).__name__}: {e}"})
    finally:
        if pool is not None:
            pool.shutdown()
    rows = []
    for (_, _, p), r in zip(points, runs):
        row = dict(p)
        row.update(r)
        if not r.get("error"):
            row.update(closed_form(p))
        rows.append(row)
    good = [r for r in rows if not r.get("error")]
    ho = held_out(good, tolerance, [c.key for c in consts])
    wall = time.perf_counter() - t0
    return {"samples": samples, "seed": seed, "tolerance": tolerance, "failed": len(rows) - len(good),
            "constants": [{"key": c.key, "prior": c.prior, "lo": c.lo, "hi": c.hi, "value": c.value,
                           "mode": c.mode, "levels": [list(x) for x in c.levels]} for c in consts],
            "held_out": ho, "summary_error": summary_error(ho),
            "summary_error_kind": "median |log(prediction / paper)| over the held-out point figures",
            "wall_s": wall, "provenance": provenance(load_config(_MONO, _FIT + MONO_SETS), _MONO, MONO_SETS)}


# --- output -------------------------------------------------------------------

def _v(x, unit) -> str:
    if x is None:
        return "n/a"
    if unit.endswith("/s"):
        for s, n in ((1e6, "M"), (1e3, "K")):
            if abs(x) >= s:
                return f"{x / s:.3g} {n}"
    return f"{x:.3g}"


def _paper(r) -> str:
    rel = {"lower": "> ", "upper": "<= "}.get(r["kind"], "")
    return rel + _v(r["paper"], r["unit"])


def table_rows(s: dict) -> list[list[str]]:
    out = []
    for r in s["held_out"]:
        band = f"{_v(r['band'][0], r['unit'])} .. {_v(r['band'][1], r['unit'])}"
        prior = f"{_v(r['prior_band'][0], r['unit'])} .. {_v(r['prior_band'][1], r['unit'])}"
        err = "n/a" if r["error"] is None else f"{r['error']:.3f}"
        if r["kind"] != "point" and r.get("holds_share") is not None:
            err += f" (holds in {r['holds_share']:.0%}, 95 % CI {r['holds_ci'][0]:.0%}..{r['holds_ci'][1]:.0%})"
        lr = "" if r["log_ratio"] is None else f"{r['log_ratio']:+.3f}"
        out.append([r["label"], _v(r["prediction"], r["unit"]), band, _paper(r), f"{r['paper_source']}",
                    lr, err, f"{r['kept']}/{r['samples']}", prior])
    return out


HEAD = ["held-out figure", "prediction", "band 5-95 %", "paper", "where", "log ratio", "error",
        "kept", "prior band 5-95 %"]


def format_text(s: dict) -> str:
    body = table_rows(s)
    w = [max(len(h), *(len(b[i]) for b in body)) if body else len(h) for i, h in enumerate(HEAD)]
    fmt = lambda cells: "  ".join(c.ljust(w[i]) for i, c in enumerate(cells)).rstrip()
    lines = [fmt(HEAD), fmt(["-" * x for x in w])] + [fmt(b) for b in body]
    se = s["summary_error"]
    lines.append("")
    lines.append(f"summary error ({s['summary_error_kind']}): {'n/a' if se is None else f'{se:.3f}'}")
    lines.append("what the other figures taught (median of the kept samples against the prior's):")
    for r in s["held_out"]:
        if r.get("shifts"):
            lines.append(f"  {r['label']}: " + ", ".join(_shift(d) for d in r["shifts"]))
    lines.append(f"{s['samples']} joint samples (seed {s['seed']}, {s['failed']} failed), tolerance "
                 f"{s['tolerance']:g}, {s['wall_s']:.1f} s")
    return "\n".join(lines)


def _shift(d: dict) -> str:
    return f"{d['key']} {d['prior_median']:.3g} -> {d['kept_median']:.3g}"


def markdown(s: dict) -> str:
    """docs/validation.md's generated table."""
    esc = lambda t: str(t).replace("|", "\\|")
    out = ["| " + " | ".join(HEAD) + " |", "|" + "---|" * len(HEAD)]
    out += ["| " + " | ".join(esc(c) for c in r) + " |" for r in table_rows(s)]
    se = s["summary_error"]
    out += ["", f"Summary error ({s['summary_error_kind']}): **{'n/a' if se is None else f'{se:.3f}'}**. "
                f"`mannavisa study validate --samples {s['samples']} --tolerance {s['tolerance']:g} "
                f"--seed {s['seed']}`: {s['samples']} joint samples, {s['failed']} failed."]
    taught = [f"* {r['label']}: " + ", ".join(f"`{_shift(d)}`" for d in r["shifts"])
              for r in s["held_out"] if r.get("shifts")]
    if taught:
        out += ["", "What the other figures taught (per held-out figure, the constants whose median over "
                    "the kept samples moved most from the prior's):", ""] + taught
    return "\n".join(out)


def doc_data(s: dict) -> dict:
    """What the generated block of docs/validation.md keeps to re-render
    its table (docgen --check)."""
    keep = ("figure", "label", "kind", "unit", "paper", "paper_source", "kept", "samples", "prior_band",
            "prediction", "band", "log_ratio", "error", "holds_share", "holds_ci", "shifts")
    return {"samples": s["samples"], "seed": s["seed"], "tolerance": s["tolerance"], "failed": s["failed"],
            "summary_error": s["summary_error"], "summary_error_kind": s["summary_error_kind"],
            "held_out": [{k: r.get(k) for k in keep} for r in s["held_out"]]}
