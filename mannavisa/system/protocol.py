"""The emulator's message kinds on the wire (msgpack envelopes, network.host.wire).

ps_batch / rm_block are what MANNA nodes send towards a VISA; descriptors,
schedule and result are the run driver's control traffic.  Packed records
travel as msgpack bin (raw bytes), never as per-triangle objects.
"""
from __future__ import annotations

import math

import numpy as np

from network.errors import WireError
from network.host import wire
from network.host.wire import decode_envelope, encode_envelope
from visa import extension, paramset, texture
from visa.errors import ParamsetError
from visa.shading import EXTENDED_MODES, MODE_FAST_PHONG, MODE_PHONG

from simtime import HORIZON_TICKS, S_PER_TICK as TICK
from visa.node import TIMELINE_COLUMNS, TL_DRAIN

from ..errors import user_message
from ..stats import CHANNEL_KEYS, TRIANGLE_KEYS
from .records import (MESSAGE_COLUMNS, DepthPart, LinkMessages, NodeFinish, PsetStream, Schedule,
                      UnitResult, split_records as _split)

_int = (int, None)


def _layout(v, body):
    return v in paramset.LAYOUTS or f"unknown layout {v!r}"


def _pset_len(v, body):
    n, rs = body.get("n"), body.get("record_size")
    lay = body.get("layout")
    if lay in paramset.LAYOUTS and type(rs) is int and rs < paramset.record_size(lay):
        return f"record_size {rs} is shorter than layout {lay!r} ({paramset.record_size(lay)} bytes)"
    if type(n) is int and type(rs) is int and len(v) != n * rs:
        return f"{len(v)} bytes of data for n={n} x record_size={rs}"
    return True


def _int_table(v, cols):
    try:
        a = wire.unpack_array(v)
    except WireError as e:
        # the reason, as the one clear line a user reads, without the sender
        return None, user_message(e).split(": ", 1)[-1]
    if a.dtype != np.int64 or a.ndim != 2 or a.shape[1] != cols:
        return None, f"expected an (N, {cols}) int64 table, got {a.dtype} {a.shape}"
    return a, None


def _batches(v, body):
    """(B, 3) int64 table of [seq, start, count], starts increasing."""
    a, err = _int_table(v, 3)
    if err:
        return err
    n = body.get("n")
    if len(a) and a[0, 0] != body.get("seq"):
        return f"first batch seq {int(a[0, 0])} differs from the frame's seq {body.get('seq')}"
    if len(a) and ((a[:, 0] < 0).any() or (a[:, 2] < 1).any() or (np.diff(a[:, 1]) <= 0).any()
                   or a[0, 1] < 0 or (type(n) is int and (a[:, 1] + a[:, 2] > n).any())):
        return f"batches out of order or out of range for n={n}"
    return True


def _phases(v, body):
    """(B,) int64 RM phase of each batch (manna.rmplan), 0..63."""
    try:
        a = wire.unpack_array(v)
    except WireError as e:
        return user_message(e).split(": ", 1)[-1]
    if a.dtype != np.int64 or a.ndim != 1:
        return f"expected an int64 vector, got {a.dtype} {a.shape}"
    b = body.get("batches")
    nb = None
    if isinstance(b, dict):
        try:
            nb = len(wire.unpack_array(b))
        except WireError:
            nb = None
    if nb is not None and len(a) != nb:
        return f"{len(a)} phases for {nb} batches"
    if len(a) and ((a < 0).any() or (a > 63).any() or (np.diff(a) < 0).any()):
        return "phases out of range or decreasing"
    return True


def _desc_rows(v, body):
    a, err = _int_table(v, 7)
    return err or True


def _i64_vector(v, body):
    try:
        a = wire.unpack_array(v)
    except WireError as e:
        return user_message(e).split(": ", 1)[-1]
    return (a.dtype == np.int64 and a.ndim == 1) or f"expected an int64 vector, got {a.dtype} {a.shape}"


def _side_len(v, body):
    if v is not None and len(v) != body.get("n", -1) * 27 * 8:
        return f"side data of {len(v)} bytes for n={body.get('n')}"
    return True


def _rm_len(v, body):
    k, s = body.get("n_maps"), body.get("rm_size")
    if type(k) is int and k not in (1, 3):
        return f"n_maps must be 1 or 3 (one RM bank: L, or R G B), got {k}"
    if type(k) is int and type(s) is int and len(v) != k * s * s * 2:
        return f"{len(v)} bytes of RM data for {k} maps of {s}x{s}"
    return True


# The kind strings are frozen wire literals of schema version 1.
for _k, _s in {
    "ps_batch": {"frame": _int, "channel": _int, "node": _int, "seq": _int, "n": _int,
                 "record_size": _int, "layout": (str, _layout), "data": (bytes, _pset_len),
                 "batches": (dict, _batches),
                 "side": ((bytes, type(None)), _side_len),
                 # optional: only a stream whose frame reloads RM slots has it
                 "phases": ((dict, type(None)), _phases)},
    "rm_block": {"frame": _int, "channel": _int, "node": _int, "seq": _int,
                 "n_maps": _int, "rm_size": _int, "data": (bytes, _rm_len)},
    "bundle": {"items": (list, None)},
    # rows: node, seq, channel, bytes, count, is_rm, wire bytes; ready_ticks: int64 ticks;
    # manna: [[node, finish s]] (MANNA's cost model keeps float seconds)
    # view_sets: [[node, [parameter sets per view]]] (polygons, each view's once)
    "descriptors": {"rows": (dict, _desc_rows), "ready_ticks": (dict, _i64_vector), "manna": (list, None),
                    "view_sets": (list, None)},
    # times in int64 ticks (simtime): arrivals, each link's busy time, the network's end
    "schedule": {"channels": (list, None), "links": (list, None), "net_end_ticks": _int},
    "result": {"channels": (list, None)},
}.items():
    if _k not in wire.registered_kinds():
        wire.register_kind(_k, _s)


def encode_psets(frame, channel, node, seq, data: np.ndarray, layout: str, side=None,
              batches=None, phases=None) -> bytes:
    """One node's parameter sets for one channel and frame: the link
    messages (batches: [seq, start, count]) travel in one envelope;
    phases: each batch's RM phase when the frame has several."""
    if batches is None:
        batches = [[seq, 0, int(data.shape[0])]] if data.shape[0] else []
    batches = np.asarray(batches, np.int64).reshape(-1, 3)
    body = {
        "frame": frame, "channel": channel, "node": node, "seq": seq, "n": int(data.shape[0]),
        "batches": wire.pack_array(batches),
        "record_size": int(data.shape[1]) if data.ndim == 2 else paramset.record_size(layout),
        "layout": layout, "data": data.tobytes(),
        "side": None if side is None else np.ascontiguousarray(side, np.float64).tobytes()}
    if phases is not None:
        body["phases"] = wire.pack_array(np.asarray(phases, np.int64).reshape(-1))
    return encode_envelope("ps_batch", node, body)


def encode_rm(frame, channel, node, seq, maps: np.ndarray) -> bytes:
    return encode_envelope("rm_block", node, {
        "frame": frame, "channel": channel, "node": node, "seq": seq,
        "n_maps": int(maps.shape[0]), "rm_size": int(maps.shape[1]),
        "data": np.ascontiguousarray(maps, "<u2").tobytes()})


def decode_payload(data: bytes, sender: str, rm_size: int, layout: str):
    """-> (kind, body) with numpy arrays, fully validated, or WireError."""
    env = decode_envelope(data, sender_name=sender)
    kind, body = payload_of(env, sender, rm_size, layout)
    if kind == "pset":
        body = {"fields": body.fields(), "side": body.side, "n": body.n,
                "batches": body.batches.tolist()}
    return kind, body


def _check_records(base: np.ndarray, layout: str) -> np.ndarray:
    """visa.paramset.unpack's checks (record header, checksum) without the
    unpacking; returns the control words (int64)."""
    return paramset.checked_ctrl(np.ascontiguousarray(base), layout)


def payload_of(env, sender: str, rm_size: int, layout: str):
    """Validate the payload of a decoded ps_batch / rm_block envelope:
    -> ("pset", PsetStream) or ("rm", {"maps"}), or WireError naming sender."""
    b = env.body
    if env.kind == "ps_batch":
        if b["layout"] != layout:
            raise WireError(f"frame from {sender}: layout {b['layout']!r}, expected {layout!r}")
        arr = np.frombuffer(b["data"], np.uint8).reshape(b["n"], b["record_size"])
        try:
            base, ext = _split(arr, layout)
            ctrl = _check_records(base, layout)
            if texture.is_texture_ext(ext):
                texture.split(ext)      # the texture records' headers and checksums
            elif ext is not None:
                # fast-phong / polar-angle: the extension record rides behind
                # each parameter set; validate it now (all or nothing)
                modes = np.unique(paramset.mode_of(ctrl))
                if len(modes) != 1 or int(modes[0]) not in EXTENDED_MODES:
                    raise ParamsetError("extension records on parameter sets of modes "
                                        f"{modes.tolist()}")
                extension.unpack_ext(ext, int(modes[0]))
            elif b["n"] and (paramset.mode_of(ctrl) >= MODE_FAST_PHONG).any():
                raise ParamsetError("mode 3/4 parameter sets without extension records")
            if "side" not in b:
                raise ParamsetError("no 'side' field (None when the sets carry no side data)")
            if b["side"] is None and b["n"] and (paramset.mode_of(ctrl) == MODE_PHONG).any():
                raise ParamsetError("phong parameter sets without their side data")
        except ParamsetError as e:
            raise WireError(f"frame from {sender}: {e}") from None
        side = None if b["side"] is None else np.frombuffer(b["side"], np.float64).reshape(b["n"], 3, 9)
        ph = b.get("phases")
        return "pset", PsetStream(b["n"], layout, base, ext, side, wire.unpack_array(b["batches"]),
                                  None if ph is None else wire.unpack_array(ph))
    if env.kind == "rm_block":
        if b["rm_size"] != rm_size:
            raise WireError(f"frame from {sender}: RM of size {b['rm_size']}, expected {rm_size}")
        maps = np.frombuffer(b["data"], "<u2").reshape(b["n_maps"], rm_size, rm_size)
        return "rm", {"maps": maps}
    raise WireError(f"frame from {sender}: unexpected kind {env.kind!r}")


# -- the run's control messages: encoders and checked decoders ---------------
# Each decoder checks everything the model will read and returns the named
# records of system/records.py, or raises a WireError naming the sender.
def _bad(sender: str, what: str):
    return WireError(f"frame from {sender}: {what}")


def encode_descriptors(rank: int, msgs: "LinkMessages", finish: list) -> bytes:
    """A rank's link messages of the frame (their table and ready times),
    its MANNA nodes' finish times and parameter sets per view."""
    return encode_envelope("descriptors", rank, {
        "rows": wire.pack_array(msgs.table()), "ready_ticks": wire.pack_array(msgs.ready_ticks),
        "manna": [[n.node, n.finish_s] for n in finish],
        "view_sets": [[n.node, n.view_sets, n.triangles] for n in finish]})


def decode_descriptors(data: bytes, r: int, n_nodes: int, n_units: int, n_views: int):
    """-> (LinkMessages, [NodeFinish]) of rank r, checked before the
    network model uses them."""
    who = f"rank {r}"
    b = decode_envelope(data, "descriptors", who).body
    rows, ready = wire.unpack_array(b["rows"], who), wire.unpack_array(b["ready_ticks"], who)
    manna, view_sets = b["manna"], b.get("view_sets")
    if rows.dtype != np.int64 or rows.ndim != 2 or rows.shape[1] != len(MESSAGE_COLUMNS):
        raise _bad(who, f"descriptor table of shape {rows.shape}, expected (N, 7)")
    if ready.dtype != np.int64 or ready.shape != (len(rows),):
        raise _bad(who, "descriptor ready times do not match the table")
    if len(rows) and ((rows[:, 0] < 0).any() or (rows[:, 0] >= n_nodes).any() or (rows[:, 1] < 0).any()
                      or (rows[:, 1] >= (1 << 24)).any() or (rows[:, 2] < 0).any()
                      or (rows[:, 2] >= n_units).any() or (rows[:, 3:7] < 0).any()
                      or (rows[:, [3, 6]] > wire.MAX_ENVELOPE_BYTES).any()
                      or not np.isin(rows[:, 5], (0, 1)).all()
                      or not ((ready >= 0).all() and (ready < HORIZON_TICKS).all())):
        raise _bad(who, "descriptor with a node, channel, size or time out of range")
    if not all(isinstance(m, list) and len(m) == 2 and type(m[0]) is int and 0 <= m[0] < n_nodes
               and isinstance(m[1], (int, float)) and not isinstance(m[1], bool)
               and math.isfinite(m[1]) and m[1] >= 0 for m in manna):
        raise _bad(who, "bad MANNA node finish times")
    if not (isinstance(view_sets, list) and all(
            isinstance(x, list) and len(x) == 3 and type(x[0]) is int and 0 <= x[0] < n_nodes
            and isinstance(x[1], list) and len(x[1]) == n_views
            and all(type(n) is int and 0 <= n < (1 << 40) for n in x[1])
            and isinstance(x[2], list) and len(x[2]) == n_views
            and all(isinstance(c, list) and len(c) == len(TRIANGLE_KEYS)
                    and all(type(n) is int and 0 <= n < (1 << 40) for n in c) for c in x[2])
            for x in view_sets)):
        raise _bad(who, "bad parameter-set counts per view")
    sets = {x[0]: (x[1], x[2]) for x in view_sets}
    zero = ([0] * n_views, [[0] * len(TRIANGLE_KEYS) for _ in range(n_views)])
    finish = [NodeFinish(m[0], m[1], *sets.get(m[0], zero)) for m in manna]
    return LinkMessages.from_table(rows, ready), finish


def encode_schedule(s: "Schedule") -> bytes:
    """The network model's schedule; its times int64 ticks (simtime)."""
    return encode_envelope("schedule", 0, {
        "channels": [[wire.pack_array(ids), wire.pack_array(np.asarray(arr, np.int64))] for ids, arr in s.arrivals],
        "links": [[n, int(b), int(busy)] for n, b, busy in s.links], "net_end_ticks": int(s.net_end_ticks)})


def _tick(v) -> bool:
    """A virtual time on the wire: an int of ticks in [0, HORIZON_TICKS)."""
    return type(v) is int and 0 <= v < HORIZON_TICKS


def decode_schedule(data: bytes, n_units: int) -> "Schedule":
    who = "rank 0"
    sched = decode_envelope(data, "schedule", who).body
    ch, links = sched["channels"], sched["links"]
    if not (isinstance(ch, list) and len(ch) == n_units and all(isinstance(c, list) and len(c) == 2 for c in ch)):
        raise _bad(who, f"schedule for {len(ch) if isinstance(ch, list) else '?'} channels, expected {n_units}")
    arrivals = []
    for c in ch:
        ids, arr = wire.unpack_array(c[0], who), wire.unpack_array(c[1], who)
        if ids.dtype != np.int64 or arr.dtype != np.int64 or ids.shape != arr.shape or ids.ndim != 1:
            raise _bad(who, "schedule ids and arrival times (int64 ticks) do not match")
        if not ((arr >= 0).all() and (arr < HORIZON_TICKS).all()):
            raise _bad(who, "schedule arrival time out of range")
        arrivals.append((ids, arr))
    net_end = sched["net_end_ticks"]
    if not _tick(net_end):
        raise _bad(who, "bad network end time")
    # a link is busy within the frame's network time (a frame's per-frame
    # bottleneck reads these)
    if not all(isinstance(l, list) and len(l) == 3 and type(l[0]) is str and type(l[1]) is int
               and l[1] >= 0 and _tick(l[2]) and l[2] <= net_end for l in links):
        raise _bad(who, "bad link statistics in the schedule")
    return Schedule(arrivals, [tuple(l) for l in links], net_end)


#: a VISA's statistics of one frame: the stats.json channel keys the run
#: writes (mannavisa/stats.py), times (``_s``) float seconds, counts ints
_STAT_KEYS = {k for k, (by, _) in CHANNEL_KEYS.items() if by in ("both", "run")}
STAT_TIMES = tuple(sorted(k for k in _STAT_KEYS if k.endswith("_s")))
STAT_COUNTS = tuple(sorted(_STAT_KEYS - set(STAT_TIMES)))
#: and its times as the model reads them, int ticks (visa.node.VisaNode.frame_ticks)
RESULT_TICKS = ("end", "busy", "fb_stall", "texture_stall", "fcm_init", "pipeline_drain")


def encode_results(rank: int, results: list) -> bytes:
    """A rank's VISAs' frame results ([UnitResult])."""
    out = []
    for u in results:
        res = {"channel": u.unit, "stats": u.stats, "ticks": dict(u.ticks),
               "image": None, "planes": list(u.planes), "timeline": wire.pack_array(u.timeline)}
        if u.planes:
            res["image"] = np.ascontiguousarray(u.image).tobytes()
        if u.depth is not None:
            d = u.depth
            res["depth"] = {"pixels": d.pixels, "runs": d.runs, "z": None, "mask": None}
            if d.z is not None:
                res["depth"]["z"], res["depth"]["mask"] = wire.pack_array(d.z), wire.pack_array(d.written)
        out.append(res)
    return encode_envelope("result", rank, {"channels": out})


def _check_timeline(who, tl, n_deliveries):
    """A VISA's timeline of the frame: time-ordered intervals of known
    kinds, each naming one of its deliveries (or none)."""
    if tl.dtype != np.int64 or tl.ndim != 2 or tl.shape[1] != TIMELINE_COLUMNS:
        raise _bad(who, f"VISA timeline of shape {tl.shape}, expected (N, {TIMELINE_COLUMNS})")
    if len(tl) and ((tl[:, 0] < 0).any() or (tl[:, 0] > TL_DRAIN).any() or (tl[:, 1] < 0).any()
                    or (tl[:, 2] < tl[:, 1]).any() or (tl[:, 2] >= HORIZON_TICKS).any()
                    or (tl[1:, 1] < tl[:-1, 2]).any() or (tl[:, 3] < 0).any()
                    or (tl[:, 4] < -1).any() or (tl[:, 4] >= n_deliveries).any()):
        raise _bad(who, "VISA timeline with an interval out of order or out of range")


def _check_depth(who, d, npix, shade) -> DepthPart:
    if not (isinstance(d, dict) and type(d.get("pixels")) is int and type(d.get("runs")) is int
            and 0 <= d["runs"] <= d["pixels"] <= npix):
        raise _bad(who, "depth-compositing result without valid pixel counts")
    out = DepthPart(d["pixels"], d["runs"])
    if shade:
        z, m = wire.unpack_array(d["z"], who), wire.unpack_array(d["mask"], who)
        if z.dtype != np.uint32 or m.dtype != np.bool_ or z.shape != (npix,) or m.shape != (npix,):
            raise _bad(who, "depth-compositing z or mask of the wrong type or size")
        out.z, out.written = z, m
    return out


def decode_results(data: bytes, r: int, n_units: int, shape: tuple, n_deliveries: dict,
                   depth_units: set, shade: bool) -> list:
    """-> [UnitResult] of rank r, checked: statistics, image planes, the
    timeline against the unit's n_deliveries, and each depth unit's part."""
    who = f"rank {r}"
    h, w = shape
    npix = h * w
    body = decode_envelope(data, "result", who).body
    out = []
    for c in body["channels"]:
        if not (isinstance(c, dict) and {"channel", "stats", "image", "planes", "timeline"} <= set(c)
                and type(c["channel"]) is int and 0 <= c["channel"] < n_units
                and isinstance(c["stats"], dict) and isinstance(c["planes"], list)):
            raise _bad(who, "malformed channel result")
        st = c["stats"]
        if set(st) != _STAT_KEYS:
            odd = sorted(map(str, set(st) ^ _STAT_KEYS))
            raise _bad(who, f"channel result with statistics {', '.join(odd)[:80]} "
                            f"{'missing or unexpected' if len(odd) > 1 else ('unexpected' if odd[0] in st else 'missing')}")
        for k in STAT_COUNTS:
            v = st[k]
            if not (type(v) is int and 0 <= v < (1 << 62)):
                raise _bad(who, f"channel result without a valid {k}")
        for k in STAT_TIMES:
            v = st[k]
            if not (type(v) is float and math.isfinite(v) and 0 <= v < HORIZON_TICKS * TICK):
                raise _bad(who, f"channel result without a valid {k}")
        if st["busy_s"] > st["end_s"]:
            raise _bad(who, "channel result busy for longer than its frame")
        ticks = c.get("ticks")
        if not (isinstance(ticks, dict) and set(ticks) == set(RESULT_TICKS)
                and all(_tick(v) for v in ticks.values()) and ticks["busy"] <= ticks["end"]):
            raise _bad(who, f"channel result without valid times in ticks ({', '.join(RESULT_TICKS)})")
        pl = c["planes"]
        if not all(type(x) is int and 0 <= x < 3 for x in pl) or len(set(pl)) != len(pl):
            raise _bad(who, "bad image planes in a channel result")
        img = c["image"]
        if img is not None and not (isinstance(img, bytes) and len(img) == npix * len(pl)):
            raise _bad(who, "channel image of the wrong size")
        ci = c["channel"]
        tl = wire.unpack_array(c["timeline"], who)
        _check_timeline(who, tl, n_deliveries[ci])
        u = UnitResult(ci, st, tl, ticks)
        if img is not None:
            u.planes, u.image = list(pl), np.frombuffer(img, np.uint8).reshape(h, w, len(pl))
        if ci in depth_units:
            u.depth = _check_depth(who, c.get("depth"), npix, shade)
        out.append(u)
    return out


def decode_bundles(recv: list, rm_size: int, layout: str) -> list:
    """Every ps_batch / rm_block this process received (one bundle from
    each rank), validated -> payload_table items."""
    items = []
    for r, data in enumerate(recv):
        b = decode_envelope(data, "bundle", f"rank {r}").body
        for item in b["items"]:
            env = decode_envelope(item, sender_name=f"rank {r}")
            node = env.body["node"]
            what, body = payload_of(env, f"manna node {node} (rank {r})", rm_size, layout)
            if not 0 <= node < (1 << 38):
                continue            # cannot be any scheduled message
            items.append((node, env.body["seq"], body["maps"]) if what == "rm" else (node, body))
    return items
