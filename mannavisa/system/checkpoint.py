"""Checkpoints of a distributed run and resuming from them
(`mannavisa run --checkpoint-every N`, `mannavisa run --resume DIR`).

What is saved is the model's state at a frame boundary, by role id, not
by OS rank: every role (MANNA node, VISA; `Run.roles()`) gives its own
`snapshot()` and takes it back with `restore()`, and the run adds what
it holds itself (`Run.snapshot()`: RM caches and banks, the totals of
stats.json).  At the boundary nothing is in flight: the frame's messages
are delivered, the next frame's maps are in the VISAs' other RM bank.
Each rank sends its roles' snapshots to rank 0, which writes one file;
a resumed run may therefore use any process count.  A node kind added
later needs only its own snapshot/restore and an entry in `Run.roles()`.

File DIR/checkpoints/frameNNNNNN.ckpt (NNNNNN: the next frame to render):

    8 bytes   magic  b"MVCKPT\\r\\n"
    u32 BE    format version (FORMAT_VERSION)
    u64 BE    payload length
    32 bytes  SHA-256 of the payload
    payload   one msgpack envelope of kind "checkpoint" (network/host/wire.py:
              size limits, no ext types, arrays as dtype + shape + bytes;
              nothing on disk is unpickled or run).  Not compressed: zlib's
              fastest level took as long as a 1280x1024 stereo frame.

Written atomically (mannavisa/output.py); the newest KEEP are kept while
the run goes on; a run that finishes removes DIR/checkpoints/ unless
--keep-checkpoints is given.  The record holds the run's output options
(--animate, --trace, --trace-frames, --keep-checkpoints), which a resume
takes from it; a traced run's checkpoint holds the trace so far ("trace":
Trace.state()), so the resumed run writes the whole trace.
DIR/config.toml, written when a checkpointing run starts, is the config
a resume takes; each checkpoint carries the config too and the SHA-256
of its TOML text, which must match DIR/config.toml.
"""
from __future__ import annotations

import hashlib
import re
import struct
from pathlib import Path

import numpy as np

from network.errors import WireError
from network.host import wire
from network.host.wire import decode_envelope, encode_envelope, pack_array, unpack_array

from ..config import dump_config
from ..errors import UserError
from ..output import atomic_write, write_text
from ..rundir import CHECKPOINTS

FORMAT_VERSION = 2       # 2: the trace so far, the output options
MAGIC = b"MVCKPT\r\n"
_HEAD = struct.Struct(">8sIQ32s")
DIR_NAME = CHECKPOINTS
KEEP = 2
#: --checkpoint-every when not given: every 50 frames for runs longer than that
DEFAULT_EVERY = 50
_NAME = re.compile(r"frame(\d{6})\.ckpt")
_ARRAY_KEYS = {"dtype", "shape", "data"}

_int = (int, None)
for _k, _s in {
    "checkpoint_part": {"roles": (dict, None)},
    "checkpoint": {"format": _int, "frame": _int, "config_sha256": (str, None), "record": (dict, None),
                   "run": (dict, None), "roles": (dict, None), "trace": ((dict, type(None)), None)},
}.items():
    if _k not in wire.registered_kinds():
        wire.register_kind(_k, _s)


class CheckpointError(UserError):
    """A checkpoint that cannot be resumed from; the message names the
    file and the reason."""


class RunFinished(Exception):
    """--resume of a run that completed: nothing to do."""


def default_every(frames: int) -> int:
    return DEFAULT_EVERY if frames > DEFAULT_EVERY else 0


def file_name(next_frame: int) -> str:
    return f"frame{next_frame:06d}.ckpt"


def config_sha256(cfg: dict) -> str:
    return hashlib.sha256(dump_config(cfg).encode()).hexdigest()


# -- plain values <-> snapshots ---------------------------------------------
def _plain(x):
    """A snapshot with its numpy arrays as wire arrays (pack_array)."""
    if isinstance(x, np.ndarray):
        return pack_array(x)
    if isinstance(x, dict):
        return {str(k): _plain(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_plain(v) for v in x]
    if isinstance(x, np.generic):
        return x.item()
    return x


def _arrays(x, where: str):
    """Inverse of _plain: every {dtype, shape, data} map is an array again
    (a writable copy)."""
    if isinstance(x, dict):
        if set(x) == _ARRAY_KEYS:
            return unpack_array(x, where, copy=True)
        return {k: _arrays(v, where) for k, v in x.items()}
    if isinstance(x, list):
        return [_arrays(v, where) for v in x]
    return x


# -- gather (collective) and restore -------------------------------------
def gather(run) -> dict | None:
    """Every rank: its roles' snapshots to rank 0, which returns the whole
    state {"roles": {kind: {id: snapshot}}, "run": Run.snapshot()}
    (ids in order, so the file does not depend on the process count)."""
    roles = {kind: {str(i): _plain(o.snapshot()) for i, o in sorted(objs.items())}
             for kind, objs in run.roles().items()}
    # rank 0 keeps its own share (no envelope round trip)
    mine = b"" if run.rank == 0 else encode_envelope("checkpoint_part", run.rank, {"roles": roles})
    got = run.tp.gather_bytes(mine, root=0)
    if run.rank != 0:
        return None
    merged: dict = {}
    for r, data in enumerate(got):
        part = roles if r == 0 else decode_envelope(data, "checkpoint_part", f"rank {r}").body["roles"]
        for kind, objs in part.items():
            merged.setdefault(kind, {}).update(objs)
    return {"roles": {k: dict(sorted(v.items(), key=lambda kv: int(kv[0]))) for k, v in merged.items()},
            "run": _plain(run.snapshot())}


def restore(run, body: dict, path) -> int:
    """Put the saved state into this rank's run and roles; returns the
    frame to continue with."""
    try:
        run.restore(body["run"])
        for kind, objs in run.roles().items():
            for i, o in objs.items():
                o.restore(body["roles"][kind][str(i)])
    except (KeyError, TypeError, ValueError, AttributeError, WireError) as e:
        raise CheckpointError(f"{path}: the saved state does not fit this run ({type(e).__name__}: {e})") \
            from None
    return int(body["frame"])


# -- files --------------------------------------------------------------
def write(path: Path, body: dict) -> int:
    """Write one checkpoint atomically; returns its size in bytes."""
    payload = encode_envelope("checkpoint", 0, body)
    head = _HEAD.pack(MAGIC, FORMAT_VERSION, len(payload), hashlib.sha256(payload).digest())

    def put(f):
        f.write(head)
        f.write(payload)
    atomic_write(path, put)
    return len(head) + len(payload)


def read(path: Path) -> dict:
    """The checkpoint's body, verified (magic, version, length, checksum,
    envelope schema), arrays restored; CheckpointError naming the file."""
    path = Path(path)

    def bad(why):
        return CheckpointError(f"{path}: {why}")
    try:
        data = path.read_bytes()
    except OSError as e:
        raise bad(f"cannot read it ({e.strerror or e})") from None
    if len(data) < _HEAD.size:
        raise bad(f"truncated: {len(data)} bytes, shorter than the {_HEAD.size}-byte header")
    magic, version, n, digest = _HEAD.unpack_from(data)
    if magic != MAGIC:
        raise bad("not a mannavisa checkpoint (bad magic)")
    if version != FORMAT_VERSION:
        raise bad(f"checkpoint format version {version}; this mannavisa reads version {FORMAT_VERSION}")
    payload = memoryview(data)[_HEAD.size:]
    if len(payload) < n:
        raise bad(f"truncated: {len(payload)} of {n} payload bytes")
    if len(payload) > n:
        raise bad(f"{len(payload) - n} trailing byte(s) after the payload")
    if hashlib.sha256(payload).digest() != digest:
        raise bad("checksum mismatch: the file is corrupt")
    try:
        body = decode_envelope(payload, "checkpoint", str(path)).body
        body = _arrays(body, str(path))
    except WireError as e:
        raise bad(f"corrupt payload ({e})") from None
    if body["format"] != FORMAT_VERSION:
        raise bad(f"checkpoint format version {body['format']} inside a version {FORMAT_VERSION} file")
    return body


def listing(ckdir: Path) -> list[tuple[int, Path]]:
    """(next frame, path) of the checkpoint files in ckdir, oldest first."""
    if not ckdir.is_dir():
        return []
    out = []
    for p in ckdir.iterdir():
        m = _NAME.fullmatch(p.name)
        if m and p.is_file():
            out.append((int(m.group(1)), p))
    return sorted(out)


def prune(ckdir: Path, keep: int = KEEP) -> None:
    """Keep the newest `keep` checkpoints; drop temporaries of writes a
    killed process left (only rank 0 writes here, one file at a time)."""
    for _, p in listing(ckdir)[:-keep]:
        p.unlink(missing_ok=True)
    for p in ckdir.glob(".*.tmp"):
        p.unlink(missing_ok=True)


def resume_point(out) -> tuple[Path, dict]:
    """The checkpoint --resume DIR continues from: the newest, verified
    and made by DIR/config.toml's config.  RunFinished when the run in DIR
    completed; UserError / CheckpointError (one line, nothing changed)."""
    out = Path(out)
    if not out.is_dir():
        raise UserError(f"--resume {out}: no such directory")
    if (out / "stats.json").is_file():
        raise RunFinished(f"{out}: the run finished (stats.json is written); nothing to resume")
    ckdir = out / DIR_NAME
    found = listing(ckdir)
    if not found:
        raise UserError(f"--resume {out}: no checkpoint in {ckdir} (a run writes one every "
                        f"--checkpoint-every frames; runs of up to {DEFAULT_EVERY} frames write none by default)")
    frame, path = found[-1]
    hint = f"; remove it to resume from {found[-2][1].name}" if len(found) > 1 else ""
    try:
        body = read(path)
        rec = body["record"]
        cfg_file = out / "config.toml"
        try:
            have = hashlib.sha256(cfg_file.read_bytes()).hexdigest()
        except OSError:
            raise CheckpointError(f"{path}: {cfg_file} is missing, so the checkpoint's config cannot be "
                                  f"checked") from None
        if body["config_sha256"] != have or config_sha256(rec["config"]) != have:
            raise CheckpointError(f"{path}: made by another config than {cfg_file}")
        if body["frame"] != frame:
            raise CheckpointError(f"{path}: holds frame {body['frame']}, its name says {frame}")
        if not 0 < frame < rec["frames"]:
            raise CheckpointError(f"{path}: frame {frame} is outside the run's {rec['frames']} frames")
        for kind, n in rec["roles"].items():
            if list(body["roles"].get(kind, {})) != [str(i) for i in range(n)]:
                raise CheckpointError(f"{path}: the {kind} states are incomplete")
    except CheckpointError as e:
        raise CheckpointError(f"{e}{hint}") from None
    except (KeyError, TypeError) as e:
        raise CheckpointError(f"{path}: incomplete checkpoint ({type(e).__name__}: {e}){hint}") from None
    return path, body


#: the output options of `mannavisa run` a resume takes from the interrupted run
OPTIONS = {"animate": False, "trace": False, "trace_frames": None, "keep_checkpoints": False}


def make_record(cfg: dict, frames: int, every: int, config_file=None, overrides=(), notes=(),
                options: dict | None = None) -> dict:
    """What a resume needs besides the state: the run's config and command
    line as given (stats.json's provenance), its notes, frames, interval,
    output options (OPTIONS); a checkpoint adds how many roles of each kind
    its state holds."""
    return {"config": cfg, "frames": int(frames), "every": int(every),
            "config_file": None if config_file is None else str(config_file),
            "overrides": list(overrides), "notes": list(notes), "roles": {},
            "options": {k: (options or {}).get(k, v) for k, v in OPTIONS.items()}}


def remove_all(out) -> int:
    """A finished run's checkpoints (DIR/checkpoints/): removed; returns
    the bytes freed."""
    ckdir = Path(out) / DIR_NAME
    freed = 0
    for _, p in listing(ckdir):
        freed += p.stat().st_size
        p.unlink(missing_ok=True)
    if ckdir.is_dir():
        for p in ckdir.glob(".*.tmp"):
            p.unlink(missing_ok=True)
        try:
            ckdir.rmdir()
        except OSError:           # something else of the user's is in it: leave it
            pass
    return freed


def resume_line(out, path: Path, body: dict) -> str:
    """What the resumed run says it continues from."""
    f, n = int(body["frame"]), int(body["record"]["frames"])
    return (f"resuming {out} from {Path(path).relative_to(out) if Path(path).is_relative_to(out) else path}: "
            f"frames {f}-{n - 1} of {n} (frames 0-{f - 1} are on disk)")


def resume_hint(out) -> str:
    """The interrupt message's second half: how to continue (or why not)."""
    found = listing(Path(out) / DIR_NAME)
    if found:
        return (f"continue it with `mannavisa run --resume {out}` (from {found[-1][1].name}: frame "
                f"{found[-1][0]})")
    return (f"no checkpoint in {Path(out) / DIR_NAME} to resume from (--checkpoint-every N writes one "
            "every N frames)")


class Checkpointer:
    """The run loop's hooks (system/run.py run()): start() restores a
    resumed run or writes DIR/config.toml; after_frame() writes a
    checkpoint every `every` frames (a collective: every rank calls it)."""

    def __init__(self, out_dir, record: dict, resume: tuple[Path, dict] | None = None):
        self.trace = None          # rank 0 of a traced run: the Trace it fills (saved with the state)
        self.out = Path(out_dir)
        self.ckdir = self.out / DIR_NAME
        self.record = record
        self.every = int(record["every"])
        self.frames = int(record["frames"])
        self.resume = resume
        self.sha = config_sha256(record["config"])
        self.written: list[tuple[int, int]] = []       # (next frame, bytes) written by this process

    def start(self, run) -> int:
        if self.resume is not None:
            path, body = self.resume
            self.resume = None
            first = restore(run, body, path)
            if run.rank == 0 and self.trace is not None:
                saved = body.get("trace")
                if saved is None:
                    raise CheckpointError(f"{path}: made by a run without --trace; it holds no trace so far")
                try:
                    self.trace.restore(saved["events"])
                    # the run's own trace clock: where the next frame starts (ps), the links seen
                    run.model._t_ps = int(saved["t_ps"])
                    run.model._links_seen = set(saved["links_seen"])
                except (KeyError, TypeError, ValueError) as e:
                    raise CheckpointError(f"{path}: the saved trace does not fit this run "
                                          f"({type(e).__name__}: {e})") from None
            return first
        if run.rank == 0 and self.every > 0:
            write_text(self.out / "config.toml", dump_config(self.record["config"]))
        return 0

    def due(self, f: int) -> bool:
        return self.every > 0 and (f + 1) % self.every == 0 and f + 1 < self.frames

    def after_frame(self, run, f: int) -> None:
        if not self.due(f):
            return
        run.flush()               # frames 0..f are on disk before the checkpoint says so
        state = gather(run)
        if run.rank != 0:
            return
        record = {**self.record, "roles": {k: len(v) for k, v in state["roles"].items()}}
        trace = None
        if self.trace is not None:
            trace = _plain({"events": self.trace.state(), "t_ps": int(run.model._t_ps),
                            "links_seen": sorted(run.model._links_seen)})
        body = {"format": FORMAT_VERSION, "frame": f + 1, "config_sha256": self.sha,
                "record": _plain(record), "trace": trace, **state}
        n = write(self.ckdir / file_name(f + 1), body)
        self.written.append((f + 1, n))
        prune(self.ckdir)
