"""The emulator's message kinds on the wire (msgpack envelopes, network.host.wire).

ps_batch / rm_block are what MANNA nodes send towards a VISA; descriptors,
schedule and result are the run driver's control traffic.  Packed records
travel as msgpack bin (raw bytes), never as per-triangle objects.
"""
from __future__ import annotations

import numpy as np

from network.errors import WireError
from network.host import wire
from network.host.wire import decode_envelope, encode_envelope
from visa import extension, paramset, texture
from visa.errors import ParamsetError
from visa.shading import EXTENDED_MODES, MODE_FAST_PHONG, MODE_PHONG

from ..errors import user_message

_int = (int, None)
_str = (str, None)
_bytes = (bytes, None)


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


def _f64_vector(v, body):
    try:
        a = wire.unpack_array(v)
    except WireError as e:
        return user_message(e).split(": ", 1)[-1]
    return (a.dtype == np.float64 and a.ndim == 1) or f"expected a float64 vector, got {a.dtype} {a.shape}"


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
    # rows: node, seq, channel, bytes, count, is_rm, wire bytes; ready: s
    # view_sets: [[node, [parameter sets per view]]] (polygons, each view's once)
    "descriptors": {"rows": (dict, _desc_rows), "ready": (dict, _f64_vector), "manna": (list, None),
                    "view_sets": (list, None)},
    "schedule": {"channels": (list, None), "links": (list, None), "net_end": (float, None)},
    "result": {"channels": (list, None)},
}.items():
    if _k not in wire.registered_kinds():
        wire.register_kind(_k, _s)


def _split(arr, layout):
    rs = paramset.record_size(layout)
    if arr.shape[1] == rs:
        return arr, None
    return np.ascontiguousarray(arr[:, :rs]), np.ascontiguousarray(arr[:, rs:])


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


class PsetStream:
    """One decoded, fully validated ps_batch envelope: its records as they
    travelled (base parameter sets and any extension records), unpacked
    to fields only where they are rendered."""
    __slots__ = ("n", "layout", "base", "ext", "side", "batches", "phases")

    def __init__(self, n, layout, base, ext, side, batches, phases=None):
        self.n, self.layout, self.base, self.ext = n, layout, base, ext
        self.side, self.batches, self.phases = side, batches, phases

    def fields(self) -> dict:
        f = paramset.unpack_fast(self.base, self.layout, check=False)
        if texture.is_texture_ext(self.ext):
            f.update(texture.fields_of(self.ext))
        elif self.ext is not None:
            f["ext"] = self.ext
        return f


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
