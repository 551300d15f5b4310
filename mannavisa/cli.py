"""The `mannavisa` command line."""
from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

from manna.channels import channel_names
from network.host.transport import InprocTransport, MPITransport

from .config import dump_config, load_config
from .errors import INPUT_ERRORS, ConfigError, UserError, describe_error, user_message
from .launch import (STATUS_ENV, clean_partial, launch, record_done, record_error, record_pid,
                     set_orphan_cleanup, under_mpi)
from .output import write_json, write_text
from .rundir import prepare_out
from .studies.accuracy import run_study
from .studies.bandwidth import bandwidth_study, knee, parse_sweep, summary
from .studies.paper import format_table, paper_rows
from .system.driver import render_frames, summarize
from .system.frames import write_animations
from .system.run import run


def _common(p: argparse.ArgumentParser):
    p.add_argument("config", help="TOML configuration file")
    p.add_argument("--out", required=True, help="output directory (created if missing)")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="SECTION.KEY=VALUE",
                   help="override a config key (repeatable)")
    p.add_argument("--frames", type=int, default=1, help="frames to render (default 1)")
    p.add_argument("--force", action="store_true", help="overwrite an existing run in --out")


def _animate(p: argparse.ArgumentParser):
    p.add_argument("--animate", action="store_true",
                   help="also write each channel's frames (and the anaglyph / panorama) as one "
                        "animated PNG, animation-<channel>.png (25 frames/s)")


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="mannavisa", description="MANNA + VISA emulator")
    sub = ap.add_subparsers(dest="cmd", required=True)
    r = sub.add_parser("render", help="single-process pipeline: render frames of a config")
    _common(r)
    _animate(r)
    r = sub.add_parser("run", help="distributed emulation: MANNA nodes + VISA renderers over the crossbar")
    _common(r)
    _animate(r)
    r.add_argument("--np", type=int, default=None, help="OS processes (default: channels + 1)")
    r.add_argument("--embedded", action="store_true", help="every role in this process (in-process transport)")
    r.add_argument("--timeout", type=float, default=None, help="end the job after this many seconds")
    study = sub.add_parser("study", help="studies over many runs")
    ssub = study.add_subparsers(dest="study", required=True)
    r = ssub.add_parser("accuracy", help="shading methods: error against phong vs modeled cost; Figure 7")
    _common(r)
    r.add_argument("--no-envelope", action="store_true", help="skip the polygon-size/shininess sweeps")
    r.add_argument("--figure-size", type=int, default=256, help="Figure 7 image size, pixels (default 256)")
    r = ssub.add_parser("bandwidth", help="throughput sweep of any config key(s): results.csv + chart")
    _common(r)
    r.set_defaults(frames=2)   # frame 0 sends no RM: system.rm_every_frame needs 2
    r.add_argument("--sweep", action="append", default=[], required=True, metavar="SECTION.KEY=V1,V2,...",
                   help="values of a config key (once or twice; the second gives one line per value)")
    r.add_argument("--jobs", type=int, default=2, help="points run in parallel (default 2)")
    r = ssub.add_parser("paper", help="the paper's figures against the emulator's, measured now")
    r.add_argument("--json", action="store_true", help="print the rows as JSON")
    return ap


def cmd_render(args) -> int:
    cfg = load_config(args.config, args.overrides)
    if args.frames < 1:
        raise UserError(f"--frames: must be at least 1, got {args.frames}")
    out = prepare_out(args.out, args.force)
    images, per_frame, mesh = render_frames(cfg, args.frames, out, progress=sys.stderr.isatty())
    if args.animate:
        names = list(images)
        write_animations(cfg, out, args.frames, names, len(names) == 1)
    tot = summarize(per_frame)
    stats = {"config": args.config, "frames": args.frames, "mesh": mesh.name,
             "per_frame": per_frame, "totals": tot}
    write_json(Path(out) / "stats.json", stats)
    write_text(Path(out) / "config.toml", dump_config(cfg))
    print(f"{args.frames} frame(s): {tot.get('parameter_sets', 0)} parameter sets, "
          f"{tot.get('pixels_written', 0)} pixels written -> {out}")
    return 0


def _table(stats: dict, wall: float) -> str:
    vt = sum(stats["virtual_time_s"])
    u = stats["utilization"]
    ranked = sorted(stats["links"], key=lambda l: -l["utilization"])
    top = [l for l in ranked if l["utilization"] >= 0.9] or ranked[:3]   # every saturated link
    rows = [
        ("frames", f"{stats['frames']}"),
        ("virtual time", f"{vt * 1e3:.3f} ms"),
        ("wall time", f"{wall:.3f} s  (wall/virtual {wall / vt:.2f})" if vt > 0 else f"{wall:.3f} s"),
        ("polygons/s", f"{stats['polygons_per_s'] / 1e3:.1f} K"),
        ("parameter set", f"{stats['parameter_set_bytes']} bytes"),
        ("bottleneck", stats["bottleneck"]),
        ("utilisation", f"link {u['link']:.1%}  visa {u['visa']:.1%}  manna {u['manna']:.1%}"),
        ("busiest links", ", ".join(f"{l['name']} {l['utilization']:.1%}" for l in top)),
    ]
    w = max(len(k) for k, _ in rows)
    return "\n".join(f"  {k:<{w}}  {v}" for k, v in rows)


def _run_and_write(cfg, args, tp) -> int:
    t0 = time.perf_counter()
    stats, _ = run(cfg, tp, frames=args.frames, out_dir=args.out,
                   progress=tp.rank == 0 and sys.stderr.isatty())
    if tp.rank == 0:
        wall = time.perf_counter() - t0
        if args.animate:
            write_animations(cfg, args.out, args.frames, channel_names(cfg), False)
        stats["wall_time_s"] = wall
        stats["processes"] = tp.size
        write_json(Path(args.out) / "stats.json", stats)
        write_text(Path(args.out) / "config.toml", dump_config(cfg))
        print(_table(stats, wall))
    return 0


def cmd_run(args) -> int:
    if args.frames < 1:
        raise UserError(f"--frames: must be at least 1, got {args.frames}")
    cfg = load_config(args.config, args.overrides)     # fail fast, before any process starts
    if cfg["visa"]["rm_lazy"]:
        raise ConfigError(f"{args.config}: visa.rm_lazy: only `mannavisa render` computes lazy "
                          "maps (a distributed run computes each map a frame ahead)")
    if under_mpi():
        return cmd_run_worker(args)
    prepare_out(args.out, args.force)
    if args.embedded:
        return _run_and_write(cfg, args, InprocTransport())
    np_ = args.np if args.np is not None else int(cfg["system"]["channels"]) + 1
    if np_ < 1:
        raise UserError(f"--np: must be at least 1, got {np_}")
    wargs = [args.config, "--out", args.out, "--frames", str(args.frames)]
    if args.animate:
        wargs.append("--animate")
    for o in args.overrides:
        wargs += ["--set", o]
    rc = 1
    try:
        rc = launch(wargs, np_, timeout=args.timeout)
    finally:
        if rc != 0:              # failed or interrupted: no temporary file, no half frame
            clean_partial(args.out, _frame_files(cfg))
    return rc


def _frame_files(cfg) -> list[str]:
    """The image suffixes one frame of a run writes."""
    extra = {"stereo": ["anaglyph"], "look-around": ["panorama"]}.get(cfg["system"]["output"], [])
    return channel_names(cfg) + extra


def cmd_run_worker(args) -> int:
    tp = MPITransport()
    record_pid(tp.rank)
    try:
        cfg = load_config(args.config, args.overrides)
        set_orphan_cleanup(args.out, _frame_files(cfg))
        if tp.rank == 0:
            Path(args.out).mkdir(parents=True, exist_ok=True)
        rc = _run_and_write(cfg, args, tp)
        record_done(tp.rank)
        return rc
    except BaseException as e:   # one line naming the rank, then end the whole job
        what = describe_error(e)
        msg = f"rank {tp.rank}: {what}"
        record_error(tp.rank, msg)
        if not os.environ.get(STATUS_ENV):
            print(f"mannavisa: error: {msg}", file=sys.stderr, flush=True)
        tp.abort(1)
        return 1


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
    print(f"-> {out}/results.csv, pareto.png, figure7.png")
    return 0


def cmd_study_bandwidth(args) -> int:
    """mannavisa study bandwidth CONFIG --out DIR --sweep key=v1,v2,..."""
    keys = [parse_sweep(s)[0] for s in args.sweep]     # fail fast on a bad key
    load_config(args.config, args.overrides)            # ... or a bad base config
    out = prepare_out(args.out, args.force)
    rows = bandwidth_study(args.config, out, args.sweep, args.overrides, frames=args.frames,
                           jobs=args.jobs, progress=sys.stderr.isatty())
    print(summary(keys, rows))
    for line in knee(rows, keys):
        print(line)
    failed = sum(1 for r in rows if r.get("error"))
    print(f"{len(rows)} point(s), {failed} failed -> {out}/results.csv, throughput.png")
    return 0


def cmd_study_paper(args) -> int:
    """mannavisa study paper [--json]: emulator vs paper, every figure measured."""
    rows = paper_rows(progress=sys.stderr.isatty())
    if args.json:
        print(json.dumps(rows, indent=2))
    else:
        print(format_table(rows))
    return 0


def main(argv=None) -> int:
    ap = build_parser()
    args = ap.parse_args(argv)
    try:
        if args.cmd == "render":
            return cmd_render(args)
        if args.cmd == "run":
            return cmd_run(args)
        if args.cmd == "study" and args.study == "accuracy":
            return cmd_study_accuracy(args)
        if args.cmd == "study" and args.study == "bandwidth":
            return cmd_study_bandwidth(args)
        if args.cmd == "study" and args.study == "paper":
            return cmd_study_paper(args)
    except INPUT_ERRORS as e:
        print(f"mannavisa: error: {user_message(e)}", file=sys.stderr)
        return getattr(e, "exit_code", UserError.exit_code)
    except KeyboardInterrupt:
        print("mannavisa: interrupted", file=sys.stderr)
        return 130
    return 1


if __name__ == "__main__":
    sys.exit(main())
