"""``mannavisa study sensitivity CONFIG --out DIR [--samples N] [--seed S]``:
how far the assumed constants (docs/models.md; ``study constants``) move
the figures the models predict.

Points (studies.bands): the baseline, each assumed constant of the timing
model at the ends of its plausible range one at a time, N seeded joint
samples, then per figure the two corners the one-at-a-time ends point
to.  Each point runs CONFIG twice, timing only: the distributed emulation
(the ``run --embedded`` path: overall polygons/s, the bottleneck,
parameter sets per busy second of the busiest link) and its first channel's
VISA alone on frame 0 (the single-process driver: VISA polygons/s, as
``study paper``'s 15-pixel row measures it).  The points run in a
process pool (studies.pool) with a progress bar.

Timing only: no figure here needs a pixel's colour, so the VISAs skip the
RGB pipeline's colour and the frame-buffer colour write
(``FastVisa(shade=False)``: visibility, every counter and every
virtual time are the same), no reflectance map is computed for the VISA
alone, nothing is written as PNG, and each worker loads the scene's mesh,
splits it over the nodes and sets up the VISA-alone frame once for all its
points (no swept constant changes what MANNA computes, only when);
benchmarks/sensitivity.py measures what this saves.

Writes DIR/results.csv (one row per point), DIR/tornado-<figure>.png and
DIR/summary.json (per figure: the band, the constant that moves it most,
the one-at-a-time table; and claim_share: the share of joint samples in
which the paper's claim holds, the link the bottleneck and VISA alone
faster than CLAIM_FACTOR times the overall rate).
"""
from __future__ import annotations

import math
import time
from concurrent.futures.process import BrokenProcessPool
from pathlib import Path

from ..config import load_config
from .constants import model_constants      # the study assumptions too
from ..errors import UserError, describe_error
from ..output import write_csv, write_json
from ..provenance import CSV_COLUMNS, csv_fields, provenance
from ..system.driver import FrameDriver
from . import bands
from .charts import chart_tornado
from .constants import fmt
from .paper import (CLAIM_FACTOR, fmt_rate, PAPER_PARAMSETS_PER_S, PAPER_POLYGONS_PER_S, PAPER_VISA_MAX,
                    render_packed, run_figures, visa_rates)
from .pool import make_pool, run_points

#: the figures every point measures: key -> (label, unit, the paper's value
#: (None where the paper states none), the row of `study paper` it is when
#: CONFIG is that row's scene, the reference line of its tornado chart)
FIGURES = {
    "visa_polygons_per_s": ("VISA alone, polygons/s", "polygons/s", PAPER_VISA_MAX,
                            "VISA maximum, 15-pixel polygons (prediction)", (PAPER_VISA_MAX, "paper")),
    "polygons_per_s": ("overall throughput, polygons/s", "polygons/s", PAPER_POLYGONS_PER_S,
                       "overall throughput (calibration: the 96-byte record)", (PAPER_POLYGONS_PER_S, "paper")),
    "paramsets_per_link_s": ("parameter sets per busy second of the busiest link", "parameter sets/s",
                             PAPER_PARAMSETS_PER_S, "parameter sets MANNA transfers per second (prediction)",
                             (PAPER_PARAMSETS_PER_S, "paper")),
    # the paper states no ratio: the claim's threshold is a line, not a paper value
    "visa_to_overall": ("VISA alone / overall throughput", "x", None,
                        f"the claim's factor: more than {CLAIM_FACTOR:g}", (CLAIM_FACTOR, "the claim: more than")),
}
#: results.csv: column -> meaning (docs/outputs.md); the swept constants'
#: columns (SECTION.KEY) sit between "label" and "polygons_per_s"
RESULT_DOC = {
    "kind": "baseline (every constant at its default), oat (one constant at an end of its range), joint "
            "(a seeded joint sample) or corner (every constant at the end that raised, resp. lowered, a figure)",
    "label": "the point: defaults, KEY=lo / KEY=hi, sample N, or FIGURE max / min",
    "SECTION.KEY": "one column per swept assumed constant: its value at the point (the default where the "
                   "point leaves it)",
    "polygons_per_s": "overall: parameter sets into the VISAs per second of virtual time (run --embedded path)",
    "bottleneck": "the busiest resource of that run: link, manna, visa, frame-buffer or none",
    "paramsets_per_link_s": "parameter sets per second of busy time of the busiest link",
    "visa_polygons_per_s": "the first channel's VISA alone on frame 0: parameter sets per second of VISA "
                           "time (FCM init and drain excluded), as study paper's 15-pixel row",
    "visa_to_overall": "visa_polygons_per_s / polygons_per_s",
    "claim": "True where the paper's claim holds at the point: the link is the bottleneck and "
             "visa_to_overall > 4",
    "wall_s": "wall-clock time of the point, s",
    "mannavisa": "the emulator's version",
    "commit": "git commit of the code (+modified when the checkout had changes); empty outside a git checkout",
    "config": "the point's resolved config, one line of JSON",
    "error": "why the point failed (empty when it ran)",
}
RESULT_COLUMNS = tuple(k for k in RESULT_DOC if k not in ("kind", "label", "SECTION.KEY"))
assert RESULT_COLUMNS[-4:] == CSV_COLUMNS + ("error",)
#: summary.json: key -> meaning (docs/outputs.md)
SUMMARY_DOC = {
    "config": "the config file given (null: the defaults)",
    "overrides": "the --set overrides given",
    "frames": "frames each point's distributed run renders",
    "samples": "joint samples (--samples)",
    "seed": "their seed (--seed)",
    "link_bandwidth": "the config's system.link_bandwidth, bytes/s (the claim's rate)",
    "constants": "the swept assumed constants: key, value (default), lo, hi",
    "figures": "per figure (visa_polygons_per_s, polygons_per_s, paramsets_per_link_s, visa_to_overall): "
               "label, unit, paper (the paper's value; null where it states none), paper_row, baseline, "
               "band [lo, hi]: the 5-95 % quantiles over the joint samples (null without them), envelope "
               "[lo, hi]: the range over every point (the corners included), moves_most (the constant of the largest one-at-a-time "
               "swing; null when none moves it), swing, tornado (per constant: its ends, the figure there, "
               "the swing)",
    "claim": "text, threshold (4), holds_at_baseline, joint_samples",
    "claim_share": "the share of joint samples in which the claim holds (null without joint samples)",
    "claim_share_ci": "its 95 % Wilson score interval [lo, hi] (null without joint samples)",
    "claim_samples": "the joint samples the share counts (failed ones left out)",
    "points": "points run, failed points included",
    "failed": "points that failed (their rows carry the error)",
    "wall_s": "wall-clock time of the study, s",
    "provenance": "version, commit, config file, overrides and the resolved base config, as in stats.json",
}

#: per worker process: (config, overrides) -> (the scene's mesh, the first
#: channel's parameter sets of frame 0).  No swept constant changes either:
#: every one is a timing constant (bands.assumed), which moves when things
#: happen, never what MANNA computes.
_SCENES: dict = {}
#: scenes a worker keeps (study.polygon_aspect has nine levels, study validate
#: sets up three scenes at each)
SCENE_CACHE = 32


def scene_sets(sets) -> list[str]:
    """The --set texts of a point that change the scene itself (the test
    scene's shape, studies.assumptions): the rest only move time."""
    return [t for t in sets if t.startswith("scene.")]


def _scene(config, overrides):
    key = (config, tuple(overrides))
    if key not in _SCENES:
        if len(_SCENES) >= SCENE_CACHE:
            _SCENES.pop(next(iter(_SCENES)))
        drv = FrameDriver(load_config(config, list(overrides)), channels=1, shade=False)
        cf, = drv.frame(0)
        _SCENES[key] = (drv.mesh, cf.out.packed)
    return _SCENES[key]


def claim_holds(row: dict) -> bool:
    """The paper's claim at one point: the link is the bottleneck and VISA
    alone takes more than CLAIM_FACTOR times the overall rate."""
    return row.get("bottleneck") == "link" and row.get("visa_to_overall", 0.0) > CLAIM_FACTOR


def point_row(config, overrides, kind, label, sets, frames, values=None) -> dict:
    """One point: CONFIG with the point's --set texts, timing only; a
    result row (never raises: a failure is the row's error).  values: the
    point's constants (default: read from the --set texts)."""
    row = {"kind": kind, "label": label}
    row.update(dict(s.split("=", 1) for s in sets) if values is None else values)
    row.update(csv_fields(None))
    try:
        t0 = time.perf_counter()
        cfg = load_config(config, list(overrides) + list(sets))
        row.update(csv_fields(cfg))
        mesh, packed = _scene(config, list(overrides) + scene_sets(sets))
        o = run_figures(cfg, frames, shade=False, mesh=mesh)
        v = visa_rates(render_packed(cfg, packed))["polygons_per_s"]
        row.update({"polygons_per_s": float(o["polygons_per_s"]), "bottleneck": o["bottleneck"],
                    "paramsets_per_link_s": float(o["paramsets_per_link_s"]),
                    "visa_polygons_per_s": float(v),
                    "visa_to_overall": v / o["polygons_per_s"] if o["polygons_per_s"] > 0 else math.nan})
        row["claim"] = claim_holds(row)
        row["wall_s"] = time.perf_counter() - t0
        row["error"] = ""
    except BaseException as e:   # a failed point is data, not the end of the study
        if isinstance(e, KeyboardInterrupt):
            raise
        row["error"] = " ".join(describe_error(e).split()) or type(e).__name__
    return row


def _values(rows, consts):
    """Fill in every constant's value (the default where a point leaves it)."""
    for r in rows:
        for c in consts:
            if c.key in r:
                r[c.key] = (int if c.integer else float)(r[c.key])
            else:
                r[c.key] = c.value
    return rows


def sensitivity_study(config, out, overrides=(), samples: int = 32, seed: int = 0, frames: int = 1,
                      jobs: int = 2, only=(), ranges=(), progress: bool = False, chart: bool = True) -> dict:
    """Run every point, write results.csv, the tornado charts and
    summary.json into `out`; returns the summary."""
    base = load_config(config, list(overrides))
    # a study assumption that maps onto no config key (study.frame_time)
    # enters none of these figures
    consts = [c for c in bands.assumed(only, ranges, cfg=base) if c.set_texts(c.hi)]
    if samples < 0:
        raise UserError(f"--samples: must be >= 0, got {samples}")
    if frames < 1:
        raise UserError(f"--frames: must be at least 1, got {frames}")
    if jobs < 1:
        raise UserError(f"--jobs: must be at least 1, got {jobs}")
    if not consts:
        raise UserError("no assumed constant to sweep")
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    config = None if config is None else str(config)
    t0 = time.perf_counter()

    def run(points, desc, pool):
        args = [(config, list(overrides), k, lab, bands.overrides(p, consts), frames, dict(p))
                for k, lab, p in points]
        return run_points(point_row, args, jobs, progress, desc=desc, pool=pool,
                          failed=lambda i, e: {"kind": points[i][0], "label": points[i][1], **points[i][2],
                                               "error": f"{type(e).__name__}: {e}"})

    first = [bands.baseline_point()] + bands.oat_points(consts) + bands.joint_points(consts, samples, seed)
    # one pool for both rounds: its workers keep their scene (the first point's set-up)
    pool = make_pool(jobs) if jobs > 1 else None
    try:
        rows = _values(run(first, "sensitivity", pool), consts)
        corners = []
        for fig in FIGURES:
            for kind, label, p in bands.corner_points(consts, rows, fig):
                if p and all(p != q for _, _, q in corners):
                    corners.append((kind, label, p))
        try:
            rows += _values(run(corners, "corners", pool), consts)
        except BrokenProcessPool:          # a worker died in the first round
            rows += _values(run(corners, "corners", None), consts)
    finally:
        if pool is not None:
            pool.shutdown()
    wall = time.perf_counter() - t0
    write_csv(out / "results.csv", ["kind", "label"] + [c.key for c in consts] + list(RESULT_COLUMNS), rows)

    ok = [r for r in rows if not r.get("error")]
    baseline = next((r for r in ok if r["kind"] == "baseline"), None)
    joint = [r for r in ok if r["kind"] == "joint"]
    units = {r["key"]: r["unit"] for r in model_constants()}
    figures = {}
    for fig, (label, unit, paper, row, ref) in FIGURES.items():
        lo, hi = bands.band(ok, fig)
        qlo, qhi = bands.quantile_band([r.get(fig) for r in joint])
        tor = bands.tornado(ok, consts, fig)
        top = tor[0] if tor and tor[0]["swing"] > 0 else None
        figures[fig] = {"label": label, "unit": unit, "paper": paper, "paper_row": row,
                        "baseline": None if baseline is None else baseline.get(fig),
                        "band": None if qlo is None else [qlo, qhi], "envelope": [lo, hi],
                        "moves_most": None if top is None else top["key"],
                        "swing": 0.0 if top is None else top["swing"], "tornado": tor}
        if chart and baseline is not None:
            chart_tornado(out / f"tornado-{fig}.png", label, unit, baseline[fig], tor, (lo, hi), ref,
                          f"{Path(config).name if config else 'defaults'}: {len(ok)} points, "
                          f"band over {len(consts)} assumed constants",
                          fmt_const=lambda key, v: fmt(v, units[key]))
    k_claim = sum(bool(claim_holds(r)) for r in joint)
    share = (k_claim / len(joint)) if joint else None
    ci = bands.wilson(k_claim, len(joint))
    bw = float(base["system"]["link_bandwidth"])
    summary = {
        "config": config, "overrides": list(overrides), "frames": frames, "samples": samples, "seed": seed,
        "link_bandwidth": bw,
        "constants": [{"key": c.key, "value": c.value, "lo": c.lo, "hi": c.hi} for c in consts],
        "figures": figures,
        "claim": {"text": f"at {bw / 1e6:g} MB/s the MANNA->VISA link is the bottleneck and VISA alone "
                          f"takes more than {CLAIM_FACTOR:g} x the overall rate",
                  "holds_at_baseline": None if baseline is None else bool(claim_holds(baseline)),
                  "threshold": CLAIM_FACTOR, "joint_samples": len(joint)},
        "claim_share": share, "claim_share_ci": None if share is None else list(ci),
        "claim_samples": len(joint),
        "points": len(rows), "failed": len(rows) - len(ok), "wall_s": wall,
        "provenance": provenance(base, config, overrides),
    }
    assert set(summary) == set(SUMMARY_DOC)
    write_json(out / "summary.json", summary)
    return summary


def format_summary(s: dict) -> str:
    """The lines `study sensitivity` prints."""
    lines = []
    for fig, f in s["figures"].items():
        lo, hi = f["band"] or (None, None)
        elo, ehi = f["envelope"]
        b = f["baseline"]
        lines.append(f"{f['label']}: baseline {_fmt(b, f['unit'])}, band (5-95 %) {_fmt(lo, f['unit'])} .. "
                     f"{_fmt(hi, f['unit'])}, envelope {_fmt(elo, f['unit'])} .. {_fmt(ehi, f['unit'])}" + (f", moved most by {f['moves_most']}" if f["moves_most"]
                                                  else ", no assumed constant moves it"))
    sh = s["claim_share"]
    lines.append(f"claim ({s['claim']['text']}): holds at the baseline: {s['claim']['holds_at_baseline']}; "
                 f"claim_share {'n/a' if sh is None else f'{sh:.3f}'} of {s['claim']['joint_samples']} "
                 f"joint samples" + ("" if sh is None else
                                     f" (95 % Wilson {s['claim_share_ci'][0]:.3f} .. {s['claim_share_ci'][1]:.3f})"))
    lines.append(f"{s['points']} point(s), {s['failed']} failed, {s['wall_s']:.1f} s")
    return "\n".join(lines)


def _fmt(v, unit):
    if v is None:
        return "n/a"
    return f"{v:.3g} x" if unit == "x" else fmt_rate(float(f"{v:.4g}"))
