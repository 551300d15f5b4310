"""The `mannavisa` command line."""
from __future__ import annotations

import argparse
import os
import sys
import threading
import time
from pathlib import Path

from manna.mesh.load import check_not_empty
from network.host.transport import InprocTransport, MPITransport
from visa import paramset

from . import progress
from .config import BUILTIN_MESHES, dump_config, keys_markdown, keys_table, load_config
from .errors import INPUT_ERRORS, ConfigError, UserError, describe_error, user_message
from .launch import (STATUS_ENV, await_loss_record, clean_partial, compile_helper, end_compile_helper, launch,
                     peer_lost, precompile, record_done, record_error, record_pid, report_progress,
                     set_orphan_cleanup, under_mpi)
from .output import write_json, write_text
from .provenance import git_commit, version_line
from .report import write_report
from .rundir import prepare_out
from .stats import RENDER, RUN, TRIANGLE_KEYS, complete, render_stats, summary
from .study_commands import (cmd_study_accuracy, cmd_study_bandwidth, cmd_study_constants, cmd_study_paper,
                             cmd_study_sensitivity, cmd_study_validate)
from .system.checkpoint import DEFAULT_EVERY, DIR_NAME as CHECKPOINT_DIR, listing as ck_listing
from .system.checkpoint import (OPTIONS, Checkpointer, RunFinished, default_every, make_record, remove_all,
                                resume_hint, resume_line, resume_point)
from .system.driver import render_model
from .system.frames import frame_files, frame_warnings, write_animations
from .system.run import run
from .system.trace import GZIP_EVENTS, Trace, parse_frames


def _common(p: argparse.ArgumentParser, out_required: bool = True):
    p.add_argument("config", nargs="?", default=None,
                   help="TOML configuration file (default: every key at its default; see `mannavisa keys`)")
    p.add_argument("--out", required=out_required,
                   help="output directory (created if missing)" + ("" if out_required else "; with --resume: DIR"))
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="SECTION.KEY=VALUE",
                   help="override a config key (repeatable; `mannavisa keys` lists them)")
    p.add_argument("--frames", type=int, default=1, help="frames to render (default %(default)s)")
    p.add_argument("--force", action="store_true", help="overwrite an existing run in --out")


def _action(p: argparse.ArgumentParser, dest: str) -> argparse.Action:
    return next(a for a in p._actions if a.dest == dest)


def _animate(p: argparse.ArgumentParser):
    p.add_argument("--animate", action="store_true",
                   help="also write each channel's frames (and the anaglyph / panorama) as one "
                        "animated PNG, animation-<channel>.png (25 frames/s)")


def _trace_opts(p: argparse.ArgumentParser):
    p.add_argument("--trace", action="store_true",
                   help="write the virtual timeline to DIR/trace.json (Chrome trace format: Perfetto, "
                        f"chrome://tracing); above {GZIP_EVENTS:,} events gzip-compressed, DIR/trace.json.gz")
    p.add_argument("--trace-frames", metavar="A:B", default=None,
                   help="trace frames A to B-1 only (implies --trace)")


def _trace_of(args):
    """The Trace to fill (None without --trace); checks --trace-frames."""
    if not (args.trace or args.trace_frames is not None):
        return None
    return Trace(parse_frames(args.trace_frames, args.frames),
                 {"config": Path(args.config).name if args.config else None})


#: the --out of the run this process started (the interrupt message names it)
_RUN_OUT: list = []

#: what `mannavisa run` offers that a rank started by mpiexec cannot use
NOT_UNDER_MPI = {
    "np": "the job's processes are mpiexec's -n",
    "embedded": "the ranks mpiexec started share the roles",
    "timeout": "the launcher's watchdog is not running; use your launcher's time limit",
}


def run_options(p: argparse.ArgumentParser, worker: bool = False):
    """The options of a distributed run: `mannavisa run` and the worker
    module (`python -m mannavisa.worker`), which lists the launcher's own
    options only to say why they do not apply there."""
    _common(p, out_required=False)
    _animate(p)
    _trace_opts(p)
    p.set_defaults(frames=None)       # 1, or with --resume the run's own
    _action(p, "frames").help = "frames to render (default 1; with --resume: the run's own)"
    p.add_argument("--checkpoint-every", type=int, default=None, metavar="N",
                   help=f"write a checkpoint into DIR/{CHECKPOINT_DIR}/ every N frames (default: "
                        f"{DEFAULT_EVERY} for runs longer than {DEFAULT_EVERY} frames; 0: none)")
    p.add_argument("--resume", default=None, metavar="DIR",
                   help="continue the run in DIR from its newest checkpoint (config, frames, --set, "
                        "--animate, --trace, --trace-frames and --keep-checkpoints from DIR; any process count)")
    p.add_argument("--keep-checkpoints", action="store_true",
                   help=f"keep DIR/{CHECKPOINT_DIR}/ when the run finishes (default: a finished run removes it)")
    g = p.add_argument_group("ignored under mpiexec (each gets one warning line)") if worker else p
    helps = ({k: f"ignored: {v}" for k, v in NOT_UNDER_MPI.items()} if worker else
             {"np": "OS processes (default: channels + 1); under mpiexec: mpiexec's -n",
              "embedded": "every role in this process (in-process transport)",
              "timeout": "end the job after this many seconds"})
    g.add_argument("--np", type=int, default=None, help=helps["np"])
    g.add_argument("--embedded", action="store_true", help=helps["embedded"])
    g.add_argument("--timeout", type=float, default=None, help=helps["timeout"])


class _Version(argparse._VersionAction):
    """--version, its line (which asks git for the commit) made only when
    asked for: every other command starts without running git."""

    @property
    def version(self):
        return version_line()

    @version.setter
    def version(self, value):
        pass


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="mannavisa", description="MANNA + VISA emulator")
    ap.add_argument("--version", action=_Version)
    sub = ap.add_subparsers(dest="cmd", required=True)
    r = sub.add_parser("render", help="single-process pipeline: render frames of a config",
                       description="Render frames in one process: scene -> MANNA geometry -> parameter "
                                   "sets -> VISA -> DIR/frame0000.png, stats.json, config.toml.  Times "
                                   "the VISA alone (see `run` for MANNA and the network).")
    _common(r)
    _animate(r)
    _trace_opts(r)
    r = sub.add_parser("run", help="distributed emulation: MANNA nodes + VISA renderers over the crossbar",
                       description="The distributed emulation in virtual time: MANNA nodes, the crossbar "
                                   "network and 1-4 VISA, on N OS processes under the bundled mpiexec "
                                   "(or under your own: mpiexec -n N python -m mannavisa.worker ...).")
    run_options(r)
    r = sub.add_parser("report", help="DIR/report.html of a finished run: images, charts, topology, bottleneck",
                       description="Write DIR/report.html for the --out directory of a finished "
                                   "`mannavisa run`: one self-contained page (no network needed) with the "
                                   "config, the images, each frame's virtual time by resource, the "
                                   "utilisation of every resource, the topology and the bottleneck.")
    r.add_argument("dir", help="the --out directory of a `mannavisa run`")
    r = sub.add_parser("keys", help="every config key: type, default, range, meaning",
                       description="List the config keys from the schema (docs/config.md is made "
                                   "from the same schema).")
    r.add_argument("section", nargs="?", default=None, help="only this section (e.g. camera, scene.material)")
    r.add_argument("--markdown", action="store_true", help="as the Markdown table of docs/config.md")
    study = sub.add_parser("study", help="studies over many runs")
    ssub = study.add_subparsers(dest="study", required=True)
    r = ssub.add_parser("accuracy", help="shading methods: error against phong vs modeled cost; Figure 7")
    _common(r)
    r.add_argument("--no-envelope", action="store_true", help="skip the polygon-size/shininess sweeps")
    r.add_argument("--figure-size", type=int, default=256, help="Figure 7 image size, pixels (default 256)")
    r = ssub.add_parser("bandwidth", help="throughput sweep of any config key(s): results.csv + chart")
    _common(r)
    r.set_defaults(frames=2)   # frame 0 sends no RM: system.rm_every_frame needs 2
    _action(r, "frames").help = ("frames each point renders (default %(default)s: frame 0 sends no "
                                 "reflectance maps, so system.rm_every_frame needs a second)")
    r.add_argument("--sweep", action="append", default=[], required=True, metavar="SECTION.KEY=V1,V2,...",
                   help="values of a config key (once or twice; the second gives one line per value); "
                        "every value is checked before any point runs")
    r.add_argument("--jobs", type=int, default=2, help="points run in parallel (default 2)")
    r = ssub.add_parser("paper", help="the paper's figures against the emulator's, measured now")
    r.add_argument("--json", action="store_true", help="print the rows as JSON")
    r = ssub.add_parser("constants", help="every model constant with its provenance (paper, derived, assumed)")
    r.add_argument("--json", action="store_true", help="print them as JSON")
    r.add_argument("--markdown", action="store_true", help="print docs/models.md's tables")
    r = ssub.add_parser("sensitivity", help="the assumed constants' ranges against the predicted figures: "
                                            "results.csv, tornado charts, summary.json")
    _common(r)
    r.add_argument("--samples", type=int, default=32, help="seeded joint samples (default 32)")
    r.add_argument("--seed", type=int, default=0, help="seed of the joint samples (default 0)")
    r.add_argument("--jobs", type=int, default=2, help="points run in parallel (default 2)")
    r.add_argument("--constant", dest="only", action="append", default=[], metavar="SECTION.KEY",
                   help="sweep only this assumed constant (repeatable; default: every one)")
    r.add_argument("--range", dest="ranges", action="append", default=[], metavar="SECTION.KEY=LO..HI",
                   help="replace an assumed constant's plausible range (repeatable)")
    r = ssub.add_parser("validate", help="held-out prediction: calibrate the assumed constants on the other "
                                         "paper figures, predict each held-out one (docs/validation.md)")
    r.add_argument("--json", action="store_true", help="print the result as JSON")
    r.add_argument("--samples", type=int, default=1024, help="joint samples of the priors (default 1024)")
    r.add_argument("--tolerance", type=float, default=0.2,
                   help="keep samples whose other figures are within this relative error (default 0.2)")
    r.add_argument("--seed", type=int, default=0, help="seed of the joint samples (default 0)")
    r.add_argument("--jobs", type=int, default=2, help="points run in parallel (default 2)")
    r.add_argument("--prior", dest="priors", action="append", default=[], metavar="SECTION.KEY=KIND",
                   help="replace a constant's prior: uniform, log-uniform, triangular, log-triangular")
    r.add_argument("--write-docs", action="store_true",
                   help="also rewrite the generated table of docs/validation.md")
    return ap


def _load(args, notes: list | None = None):
    """The command's config, with --frames (and --trace-frames) checked."""
    cfg = load_config(args.config, args.overrides, notes)
    if args.frames is None:
        args.frames = 1
    if args.frames < 1:
        raise UserError(f"--frames: must be at least 1, got {args.frames}")
    _trace_of(args)
    return cfg


def _say(kind: str, lines) -> None:
    for line in lines:
        print(f"mannavisa: {kind}: {line}", file=sys.stderr, flush=True)


def _files(out) -> list[str]:
    return sorted(p.name for p in Path(out).iterdir()
                  if p.is_file() and (p.suffix in (".png", ".json", ".toml") or p.name.endswith(".json.gz")))


def _write_outputs(out, stats: dict, cfg: dict, frames_end: float | None = None) -> None:
    """stats.json and config.toml, then the summary and the output path
    (stdout), then one warning line per frame that drew (next to) nothing.
    The summary's wall time is what the user waited, from the command's
    start, in parts that add up to it; a compile, on its own line too
    (frames_end: perf_counter at the end of the frames; writing follows)."""
    write_json(Path(out) / "stats.json", stats)
    write_text(Path(out) / "config.toml", dump_config(cfg))
    progress.compile_finished()
    compiled = progress.launched_compile_s() + progress.compile_seconds()
    writing = time.perf_counter() - frames_end if frames_end is not None else 0.0
    key, value = progress.wall_row(stats["wall_time_s"], writing, sum(stats["virtual_time_s"]), compiled)
    lines = summary(stats, out, _files(out)).split("\n")
    for i, line in enumerate(lines):
        if line.lstrip().startswith(key + " "):
            col = len(line) - len(line.lstrip()[len(key):].lstrip())
            lines[i] = line[:col] + value
            if compiled > 0:
                lines.insert(i + 1, f"  {'compile':<{col - 4}}  {compiled:.3f} s  numba, first run only "
                                    "(not in frames or wall/virtual)")
            break
    print("\n".join(lines), flush=True)
    _say("warning", stats["warnings"])


def cmd_render(args) -> int:
    notes: list = []
    cfg = _load(args, notes)
    out = prepare_out(args.out, args.force)
    _say("note", notes)
    trace = _trace_of(args)
    t0, c0 = time.perf_counter(), progress.compile_seconds()
    model, _, frames = render_model(cfg, args.frames, out, progress=sys.stderr.isatty(), trace=trace)
    wall = time.perf_counter() - t0 - (progress.compile_seconds() - c0)     # the compile apart
    frames_end = time.perf_counter()
    if args.animate:             # after the frames' wall time
        write_animations(cfg, out, args.frames, model.names, len(model.names) == 1)
    per_frame = [fr["channels"] for fr in frames]
    ext = max((st.get("ext_record_bytes", 0) for fr in per_frame for st in fr.values()), default=0)
    # each view's triangles: its unit's, or under tiles and depth the view's geometry
    tri = None if model.decomposition == "channels" else \
        {v: {k: sum(fr["triangles"][v][k] for fr in frames) for k in TRIANGLE_KEYS} for v in model.names}
    base = render_stats(cfg, model.unames, per_frame, model.mesh,
                        paramset.record_size(cfg["visa"]["paramset_layout"]) + ext, tri)
    stats = complete(base, RENDER, cfg, model.mesh, model.unames, args.config, args.overrides, notes,
                     frame_warnings(model.scene, base["per_frame"]), wall, 1)
    if trace is not None:
        trace.write(Path(out) / "trace.json")
    _write_outputs(out, stats, cfg, frames_end)
    return 0


def _checkpoints(cfg, args, notes, resume=None) -> Checkpointer:
    """The run's checkpoint hooks: a new run's record, or the resumed one's
    (a --checkpoint-every given again replaces its interval)."""
    if args.checkpoint_every is not None and args.checkpoint_every < 0:
        raise UserError(f"--checkpoint-every: must be 0 (none) or more, got {args.checkpoint_every}")
    if resume is not None:
        rec = dict(resume[1]["record"])
        if args.checkpoint_every is not None:
            rec["every"] = args.checkpoint_every
        return Checkpointer(args.out, rec, resume)
    every = default_every(args.frames) if args.checkpoint_every is None else args.checkpoint_every
    return Checkpointer(args.out, make_record(cfg, args.frames, every, args.config, args.overrides, notes,
                                              _options(args)))


def _options(args) -> dict:
    """The output options a resume takes from the run (checkpoint.OPTIONS)."""
    return {k: getattr(args, k, v) for k, v in OPTIONS.items()}


def _resumed(args):
    """--resume DIR: the config, notes and checkpoint of the run in DIR;
    args take the run's own CONFIG, --set, --frames and --out.  A bad or
    foreign checkpoint is a UserError (DIR unchanged); a finished run
    raises RunFinished."""
    d = args.resume
    if args.config is not None or args.overrides:
        raise UserError(f"--resume {d}: the run's config is taken from {d}; give no CONFIG or --set")
    if getattr(args, "force", False):
        raise UserError(f"--resume {d}: --force would clear the run it resumes")
    if args.out is not None and Path(args.out).resolve() != Path(d).resolve():
        raise UserError(f"--out {args.out}: --resume {d} continues in {d}")
    path, body = resume_point(d)
    rec = body["record"]
    if args.frames is not None and args.frames != rec["frames"]:
        raise UserError(f"--frames {args.frames}: the run in {d} has {rec['frames']} frames")
    args.out, args.config, args.overrides, args.frames = d, rec["config_file"], list(rec["overrides"]), rec["frames"]
    # the output options are the run's own: --animate, --trace given again must agree
    saved = rec["options"]
    for k, v in saved.items():
        given = getattr(args, k, OPTIONS[k])
        if k == "keep_checkpoints":
            setattr(args, k, bool(v or given))       # asking to keep them is always fine
        elif given != OPTIONS[k] and given != v:
            flag = "--" + k.replace("_", "-")
            was = f"{flag} {v}" if v not in (True, False, None) else (flag if v else f"no {flag}")
            raise UserError(f"{flag}: the run in {d} was started with {was}; --resume takes its options "
                            "from it")
        else:
            setattr(args, k, v)
    return rec["config"], list(rec["notes"]), (path, body)


def _run_and_write(cfg, args, tp, notes=(), resume=None) -> int:
    t0, c0 = time.perf_counter(), progress.compile_seconds()
    if tp.rank == 0:
        # stats.json's commit (two git commands) asked for while the frames
        # run, not after them (git_commit keeps its answer)
        threading.Thread(target=git_commit, daemon=True, name="provenance").start()
    trace = _trace_of(args) if tp.rank == 0 else None
    bar = None
    if progress.wanted(args.frames):
        # under the bundled launcher, which draws it; not under an mpiexec of one's own
        bar = report_progress if os.environ.get(STATUS_ENV) else not under_mpi()
    ck = _checkpoints(cfg, args, notes, resume)
    ck.trace = trace
    stats, r = run(cfg, tp, frames=args.frames, out_dir=args.out, progress=bar, trace=trace,
                   checkpoints=ck)
    if tp.rank == 0:
        frames_end = time.perf_counter()
        wall = frames_end - t0 - (progress.compile_seconds() - c0)      # the compile apart
        if args.animate:         # after the frames' wall time
            write_animations(cfg, args.out, args.frames, r.names, False)
        stats = complete(stats, RUN, cfg, r.mesh, r.unames, args.config, args.overrides, notes,
                         frame_warnings(r.scene, stats["per_frame"]), wall, tp.size)
        if trace is not None:
            trace.write(Path(args.out) / "trace.json")
        _write_outputs(args.out, stats, cfg, frames_end)
        if not args.keep_checkpoints:       # the run is whole: nothing to resume from any more
            remove_all(args.out)
    return 0


def _no_lazy(cfg, args):
    if cfg["visa"]["rm_lazy"]:
        raise ConfigError(f"{args.config or '<defaults>'}: visa.rm_lazy: only `mannavisa render` computes "
                          "lazy maps (a distributed run computes each map a frame ahead)")


def cmd_run(args) -> int:
    if under_mpi():
        return cmd_run_worker(args)
    notes: list = []
    resume = None
    if args.resume is not None:
        try:
            cfg, notes, resume = _resumed(args)       # checked before any process starts
        except RunFinished as e:
            print(f"mannavisa: {e}", flush=True)
            return 0
        _checkpoints(cfg, args, notes, resume)
        clean_partial(args.out, frame_files(cfg))     # what a killed --embedded run left
        _say("note", [resume_line(args.out, *resume)])
    else:
        if args.out is None:
            raise UserError("--out: required (or --resume DIR)")
        cfg = _load(args, notes)     # fail fast, before any process starts
        _no_lazy(cfg, args)
        _checkpoints(cfg, args, notes)
        prepare_out(args.out, args.force)
    if args.embedded:
        _say("note", notes)
        _RUN_OUT[:] = [args.out]
        helper, rc = compile_helper(cfg), 1     # a first run compiles on both cores
        try:
            rc = _run_and_write(cfg, args, InprocTransport(), notes, resume)
            return rc
        finally:
            end_compile_helper(helper, cfg if rc == 0 else None)
    np_ = args.np if args.np is not None else int(cfg["system"]["channels"]) + 1
    if np_ < 1:
        raise UserError(f"--np: must be at least 1, got {np_}")
    _check_meshes(cfg)           # a bad or empty mesh: one line here, not a rank's error
    if resume is not None:
        wargs = ["--resume", args.out]
    else:
        wargs = ([] if args.config is None else [args.config]) + ["--out", args.out, "--frames", str(args.frames)]
        for o in args.overrides:
            wargs += ["--set", o]
    if args.checkpoint_every is not None:
        wargs += ["--checkpoint-every", str(args.checkpoint_every)]
    if args.animate:
        wargs.append("--animate")
    if args.trace:
        wargs.append("--trace")
    if args.trace_frames is not None:
        wargs += ["--trace-frames", args.trace_frames]
    if args.keep_checkpoints:
        wargs.append("--keep-checkpoints")
    _RUN_OUT[:] = [args.out]
    rc = 1
    compiled = precompile(cfg)                   # once, here, before any rank starts
    bar = progress.FrameProgress(args.frames) if progress.wanted(args.frames) else None
    try:
        rc = launch(wargs, np_, timeout=args.timeout, progress=bar, compiled_s=compiled)
    finally:
        if bar is not None:
            bar.close()
        if rc != 0:              # failed or interrupted: no temporary file, no half frame
            clean_partial(args.out, frame_files(cfg))
    if rc != 0 and ck_listing(Path(args.out) / CHECKPOINT_DIR):
        # resumable: say how (a failure without a checkpoint keeps its one error line)
        print(f"mannavisa: the run in {args.out} did not finish: {resume_hint(args.out)}", file=sys.stderr)
    return rc


def _check_meshes(cfg) -> None:
    """A scene mesh file without triangles: its one line here, exit 2,
    rather than a rank's error (a quick scan: manna.mesh.load)."""
    sc = cfg["scene"]
    for m in [o["mesh"] for o in sc["objects"]] or [sc["mesh"]]:
        if m not in BUILTIN_MESHES:
            check_not_empty(m)


def _ignored(args, size: int) -> list[str]:
    """One line per launcher option a rank under mpiexec cannot use."""
    out = []
    if getattr(args, "np", None) is not None and args.np != size:
        out.append(f"--np {args.np} is ignored: {NOT_UNDER_MPI['np']} ({size})")
    if getattr(args, "embedded", False):
        out.append(f"--embedded is ignored: {NOT_UNDER_MPI['embedded']}")
    if getattr(args, "timeout", None) is not None:
        out.append(f"--timeout is ignored: {NOT_UNDER_MPI['timeout']}")
    return out


def _agree(tp, err: str) -> str:
    """Every rank's first error (rank order), known to every rank."""
    got = tp.gather_bytes(err.encode(), root=0)
    first = next((g.decode() for g in got if g), "") if tp.rank == 0 else None
    return tp.bcast_bytes(first.encode() if first is not None else None, root=0).decode()


def cmd_run_worker(args) -> int:
    """A rank of a distributed run.  Started by `mannavisa run`, the
    launcher has checked the input and prepared --out; started by the
    user's own mpiexec, the ranks check it first, together: a bad config or
    an earlier run in --out (without --force) ends every rank with status 2
    and one line from rank 0, as `mannavisa run` does."""
    tp = MPITransport()
    record_pid(tp.rank)
    launched = bool(os.environ.get(STATUS_ENV))
    notes: list = []
    resume = None
    if not launched:
        err, cfg, done = "", None, ""
        try:
            if args.resume is not None:
                cfg, notes, resume = _resumed(args)
                _checkpoints(cfg, args, notes, resume)
            else:
                if args.out is None:
                    raise UserError("--out: required (or --resume DIR)")
                cfg = _load(args, notes)
                _no_lazy(cfg, args)
                _checkpoints(cfg, args, notes)
                if tp.rank == 0:
                    prepare_out(args.out, args.force)
        except RunFinished as e:
            done = str(e)
        except INPUT_ERRORS as e:
            err = user_message(e)
        err = _agree(tp, err)
        if err:
            if tp.rank == 0:
                print(f"mannavisa: error: {err}", file=sys.stderr, flush=True)
            return UserError.exit_code
        if _agree(tp, done):
            if tp.rank == 0:
                print(f"mannavisa: {done}", flush=True)
            return 0
        if tp.rank == 0:
            _say("warning", _ignored(args, tp.size))
            _say("note", notes + ([resume_line(args.out, *resume)] if resume is not None else []))
    try:
        if launched and args.resume is not None:
            cfg, notes, resume = _resumed(args)
        elif launched:
            cfg = load_config(args.config, args.overrides, notes)
        set_orphan_cleanup(args.out, frame_files(cfg))
        if tp.rank == 0:
            Path(args.out).mkdir(parents=True, exist_ok=True)
            if launched:
                _say("note", notes)
        rc = _run_and_write(cfg, args, tp, notes, resume)
        record_done(tp.rank)
        return rc
    except BaseException as e:   # one line naming the rank, then end the whole job
        what = describe_error(e)
        msg = f"rank {tp.rank}: {what}"
        # an MPI error in a survivor is how a peer's loss shows: wait a moment for it
        mpi = type(e).__module__.startswith("mpi4py")
        lost = launched and peer_lost(tp.rank, 1.0 if mpi else 0.0)
        record_error(tp.rank, msg, after_loss=lost)
        if lost:                 # the lost peer's shell records its signal before the abort
            await_loss_record(tp.rank)
        if not launched:
            print(f"mannavisa: error: {msg}", file=sys.stderr, flush=True)
        tp.abort(1)
        return 1


def cmd_report(args) -> int:
    """mannavisa report DIR: DIR/report.html, self-contained."""
    print(f"-> {write_report(args.dir)}")
    return 0


def cmd_keys(args) -> int:
    """mannavisa keys [SECTION]: the schema, key by key."""
    print(keys_markdown(args.section) if args.markdown else keys_table(args.section))
    return 0


#: the exit status of a command whose output pipe closed (`mannavisa keys | head -1`): as
#: a command-line tool that SIGPIPE ended (128 + 13), without Python's traceback
EXIT_PIPE = 141


def main(argv=None) -> int:
    """The command line: the command's status; a closed output pipe ends
    it quietly with EXIT_PIPE."""
    try:
        try:
            return _main(argv)
        finally:                 # (argparse's --help and --version too, which exit)
            sys.stdout.flush()   # a pipe closed early fails here, not at exit
    except BrokenPipeError:
        # what is still buffered cannot go anywhere: point stdout at
        # /dev/null so the interpreter's flush at exit does not complain
        try:
            null = os.open(os.devnull, os.O_WRONLY)
            os.dup2(null, sys.stdout.fileno())
            os.close(null)
        except (OSError, ValueError):
            pass
        return EXIT_PIPE


def _main(argv=None) -> int:
    progress.announce_compiles()
    ap = build_parser()
    args = ap.parse_args(argv)
    try:
        if args.cmd == "render":
            return cmd_render(args)
        if args.cmd == "run":
            return cmd_run(args)
        if args.cmd == "report":
            return cmd_report(args)
        if args.cmd == "keys":
            return cmd_keys(args)
        if args.cmd == "study" and args.study == "accuracy":
            return cmd_study_accuracy(args)
        if args.cmd == "study" and args.study == "bandwidth":
            return cmd_study_bandwidth(args)
        if args.cmd == "study" and args.study == "paper":
            return cmd_study_paper(args)
        if args.cmd == "study" and args.study == "constants":
            return cmd_study_constants(args)
        if args.cmd == "study" and args.study == "sensitivity":
            return cmd_study_sensitivity(args)
        if args.cmd == "study" and args.study == "validate":
            return cmd_study_validate(args)
    except INPUT_ERRORS as e:
        print(f"mannavisa: error: {user_message(e)}", file=sys.stderr)
        return getattr(e, "exit_code", UserError.exit_code)
    except KeyboardInterrupt:
        hint = f": {resume_hint(_RUN_OUT[0])}" if _RUN_OUT else ""
        print(f"mannavisa: interrupted{hint}", file=sys.stderr)
        return 130
    return 1


if __name__ == "__main__":
    sys.exit(main())
