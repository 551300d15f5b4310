"""The `mannavisa study ...` commands: each reads its options, checks
them (one line and exit 2 for a bad one, before any work), runs its study
(mannavisa.studies) and prints its summary; cli.py builds their parsers."""
from __future__ import annotations

import json
import sys
from pathlib import Path

from .config import dump_config, load_config
from .docgen import write_validation
from .errors import UserError
from .output import write_text
from .rundir import prepare_out
from .studies import bands
from .studies import constants as consts
from .studies import validate as V
from .studies.accuracy import run_study
from .studies.bandwidth import base_config, bandwidth_study, check_points, knee, parse_sweep, sweep_points
from .studies.bandwidth import summary as sweep_summary
from .studies.paper_table import format_table, paper_rows
from .studies.sensitivity import format_summary, sensitivity_study


def cmd_study_accuracy(args) -> int:
    """mannavisa study accuracy CONFIG --out DIR: docs/accuracy.md."""
    cfg = load_config(args.config, args.overrides)
    if args.frames < 1:
        raise UserError(f"--frames: must be at least 1, got {args.frames}")
    out = prepare_out(args.out, args.force)
    write_text(Path(out) / "config.toml", dump_config(cfg))
    if not 16 <= args.figure_size <= 2048:
        raise UserError(f"--figure-size: must be between 16 and 2048, got {args.figure_size}")
    res = run_study(cfg, out, frames=args.frames, progress=sys.stderr.isatty(),
                    envelope=not args.no_envelope, figure7_size=args.figure_size)
    for r in res["rows"]:
        print(f"  {r['viewer']:8s} {r['method']:16s} {r['knob']:24s} {r['psnr_db']:7.2f} dB  "
              f"{r['hw_ops_per_frame']:12.4g} ops  {r['wall_s_per_frame'] * 1e3:8.1f} ms"
              + ("  pareto" if r.get("pareto_hw") else ""))
    for r in res.get("figure7", []):
        print(f"  figure 7: {r['angle_deg']:g} deg: highlight displacement {r['displacement_px']:.1f} px, "
              f"{r['psnr_db']:.1f} dB")
    print(f"-> {out}/results.csv, pareto.png, pareto-texture.png, pareto-bump.png, figure7.png")
    return 0


def cmd_study_bandwidth(args) -> int:
    """mannavisa study bandwidth CONFIG --out DIR --sweep key=v1,v2,..."""
    keys = [parse_sweep(s)[0] for s in args.sweep]     # fail fast on a bad key
    parsed = [parse_sweep(s) for s in args.sweep]
    base_config(args.config, args.overrides, sweep_points(parsed))    # ... or a bad base config
    check_points(args.config, args.overrides, sweep_points(parsed))   # ... or a bad value
    out = prepare_out(args.out, args.force)
    rows = bandwidth_study(args.config, out, args.sweep, args.overrides, frames=args.frames,
                           jobs=args.jobs, progress=sys.stderr.isatty())
    print(sweep_summary(keys, rows))
    for line in knee(rows, keys):
        print(line)
    failed = sum(1 for r in rows if r.get("error"))
    print(f"{len(rows)} point(s), {failed} failed -> {out}/results.csv, throughput.png")
    return 1 if failed else 0       # a failed point keeps its row; the study did not all run


def cmd_study_paper(args) -> int:
    """mannavisa study paper [--json]: emulator vs paper, every figure measured."""
    rows = paper_rows(progress=sys.stderr.isatty())
    if args.json:
        print(json.dumps(rows, indent=2))
    else:
        print(format_table(rows))
    return 0


def cmd_study_constants(args) -> int:
    """mannavisa study constants [--json | --markdown]."""
    if args.json:
        print(consts.dumps())
    elif args.markdown:
        print(consts.markdown(), end="")
    else:
        print(consts.text())
    return 0


def cmd_study_sensitivity(args) -> int:
    """mannavisa study sensitivity CONFIG --out DIR [--samples N] [--seed S]."""
    if args.samples < 0:
        raise UserError(f"--samples: must be >= 0, got {args.samples}")
    bands.assumed(args.only, args.ranges)              # fail fast on a bad constant or range
    load_config(args.config, args.overrides)
    out = prepare_out(args.out, args.force)
    s = sensitivity_study(args.config, out, args.overrides, samples=args.samples, seed=args.seed,
                          frames=args.frames, jobs=args.jobs, only=args.only, ranges=args.ranges,
                          progress=sys.stderr.isatty())
    print(format_summary(s))
    print(f"-> {out}/results.csv, summary.json, tornado-*.png")
    return 0


def cmd_study_validate(args) -> int:
    """mannavisa study validate [--json] [--samples N] [--tolerance T] [--seed S]."""
    s = V.validate_study(samples=args.samples, tolerance=args.tolerance, seed=args.seed, jobs=args.jobs,
                         priors=args.priors, progress=sys.stderr.isatty())
    print(json.dumps(s, indent=2) if args.json else V.format_text(s))
    if args.write_docs:
        write_validation(s)
    return 0
