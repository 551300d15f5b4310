"""Wire envelopes between ranks: msgpack only (never pickle).

An envelope is the msgpack map
``{"magic": "MV", "v": SCHEMA_VERSION, "kind": str, "src": int, "body": map}``.
Bodies hold ints, floats, str, bytes (msgpack bin: packed numpy record
buffers travel as bin, never as lists), bools, None, lists and maps with str
keys.  Each kind has a schema registered with ``register_kind``.

``decode_envelope`` is all-or-nothing: size limits are set on the unpacker, ext
types are refused, and the whole envelope is validated before anything is
returned.  Every problem raises one ``WireError`` line naming the sender.
Error texts call an envelope a "frame" ("frame from rank 0: ..."): users
and tests know them by those words.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass
from typing import Any, Callable, Mapping

import msgpack
import numpy as np

from ..errors import WireError

__all__ = ["SCHEMA_VERSION", "MAGIC", "Envelope", "encode_envelope", "decode_envelope",
           "register_kind", "registered_kinds", "pack_array", "unpack_array",
           "MAX_ENVELOPE_BYTES", "DTYPES"]

SCHEMA_VERSION = 1
MAGIC = "MV"
# One envelope carries at most one rank's share of a frame's parameter sets;
# 1e6 sets x 96 B ~ 96 MB, so 512 MiB leaves headroom but bounds memory.
MAX_ENVELOPE_BYTES = 512 * 1024 * 1024
MAX_ITEMS = 16 * 1024 * 1024   # array / map entries
MAX_DEPTH = 32                 # nesting of lists/maps in a body

_TOP_KEYS = ("magic", "v", "kind", "src", "body")

# kind -> (schema, check)
_KINDS: dict[str, tuple[dict, Callable | None]] = {}

Check = Callable[..., Any]


@dataclass(frozen=True)
class Envelope:
    kind: str
    src: int
    body: dict
    version: int = SCHEMA_VERSION


def register_kind(kind: str, schema: Mapping[str, tuple], check: Check | None = None,
                  replace: bool = False) -> None:
    """Register an envelope kind.

    ``schema`` maps field -> ``(type, check)``: ``type`` is a type or tuple
    of types (``int`` never matches bool; ``float`` also accepts int; include
    ``type(None)`` for optional values); ``check(value, body)`` returns
    True/None when fine, else False or a message.  ``check(body)`` is an
    optional whole-body check with the same convention.  Fields not in the
    schema are rejected.
    """
    if not isinstance(kind, str) or not kind:
        raise ValueError("kind must be a non-empty str")
    if kind in _KINDS and not replace:
        raise ValueError(f"frame kind {kind!r} already registered")
    norm = {}
    for field, spec in schema.items():
        if not isinstance(spec, tuple) or len(spec) != 2:
            raise ValueError(f"schema of {kind}.{field} must be (type, check)")
        typ, chk = spec
        types = typ if isinstance(typ, tuple) else (typ,)
        for t in types:
            if t not in (int, float, str, bytes, bool, list, dict, type(None)):
                raise ValueError(f"schema of {kind}.{field}: unsupported type {t!r}")
        norm[field] = (types, chk)
    _KINDS[kind] = (norm, check)


def registered_kinds() -> list[str]:
    return sorted(_KINDS)


# ------------------------------------------------------------------ encode
def _default(obj):
    # numpy scalars are common in bodies; arrays must go through pack_array.
    if isinstance(obj, np.bool_):
        return bool(obj)
    if isinstance(obj, np.integer):
        return int(obj)
    if isinstance(obj, np.floating):
        return float(obj)
    if isinstance(obj, (bytearray, memoryview)):
        return bytes(obj)
    if isinstance(obj, np.ndarray):
        raise TypeError("numpy arrays must be sent via pack_array()")
    raise TypeError(f"cannot put {type(obj).__name__} on the wire")


def encode_envelope(kind: str, sender: int, body: dict) -> bytes:
    """Pack one envelope; the body is checked against its kind's schema first."""
    if not isinstance(body, dict):
        raise TypeError("frame body must be a dict")
    data = msgpack.packb({"magic": MAGIC, "v": SCHEMA_VERSION, "kind": kind,
                          "src": sender, "body": body},
                         use_bin_type=True, default=_default, strict_types=False)
    # Validate the packed form so a sender can never emit what a receiver
    # would reject (e.g. numpy ints converted, tuples become lists).
    try:
        _validate(msgpack.unpackb(data, raw=False, strict_map_key=True), None)
    except _Bad as e:
        raise ValueError(f"refusing to encode {kind!r} frame: {e}") from None
    if len(data) > MAX_ENVELOPE_BYTES:
        raise ValueError(f"{kind!r} frame of {len(data)} bytes exceeds {MAX_ENVELOPE_BYTES}")
    return data


# ------------------------------------------------------------------ decode
class _Bad(Exception):
    pass


def _refuse_ext(code, data):
    raise _Bad(f"msgpack ext type {code} not allowed")


def _type_name(v) -> str:
    return type(v).__name__


def _is(v, types) -> bool:
    t = type(v)
    if t is bool:
        return bool in types
    if t is int:
        return int in types or float in types
    return t in types


def _check_value(v, depth: int, where: str) -> None:
    # Iterative walk: bounded depth, str keys only.
    stack = [(v, depth, where)]
    while stack:
        x, d, w = stack.pop()
        if d > MAX_DEPTH:
            raise _Bad(f"{w}: nested deeper than {MAX_DEPTH}")
        t = type(x)
        if t is dict:
            for k, y in x.items():
                if type(k) is not str:
                    raise _Bad(f"{w}: map key of type {_type_name(k)}")
                stack.append((y, d + 1, f"{w}.{k}"))
        elif t is list:
            for i, y in enumerate(x):
                stack.append((y, d + 1, f"{w}[{i}]"))
        elif t is float:
            pass
        elif t not in (int, str, bytes, bool, type(None)):
            raise _Bad(f"{w}: value of type {_type_name(x)}")


def _verdict(res, what: str) -> None:
    if res is None or res is True:
        return
    if res is False:
        raise _Bad(f"{what} failed its check")
    raise _Bad(f"{what}: {res}")


def _validate(obj, expect_kind) -> Envelope:
    if type(obj) is not dict:
        raise _Bad(f"frame is a {_type_name(obj)}, not a map")
    keys = set(obj)
    if obj.get("magic") != MAGIC:
        raise _Bad(f"bad magic {obj.get('magic')!r} (expected {MAGIC!r})")
    v = obj.get("v")
    if type(v) is not int:
        raise _Bad(f"schema version is {_type_name(v)}, not int")
    if v != SCHEMA_VERSION:
        raise _Bad(f"schema version {v}, expected {SCHEMA_VERSION}")
    missing = [k for k in _TOP_KEYS if k not in keys]
    if missing:
        raise _Bad(f"missing field(s) {', '.join(missing)}")
    extra = sorted(str(k) for k in keys - set(_TOP_KEYS))
    if extra:
        raise _Bad(f"unexpected field(s) {', '.join(extra)}")
    kind = obj["kind"]
    if type(kind) is not str:
        raise _Bad(f"kind is {_type_name(kind)}, not str")
    if expect_kind is not None and kind != expect_kind:
        raise _Bad(f"expected kind {expect_kind!r}, got {kind!r}")
    if kind not in _KINDS:
        raise _Bad(f"unknown frame kind {kind!r}")
    src = obj["src"]
    if type(src) is not int or src < 0:
        raise _Bad(f"src must be an int >= 0, got {src!r:.40}")
    body = obj["body"]
    if type(body) is not dict:
        raise _Bad(f"body is {_type_name(body)}, not a map")
    _check_value(body, 1, "body")
    schema, whole = _KINDS[kind]
    for f in body:
        if f not in schema:
            raise _Bad(f"{kind}: unexpected field {f!r}")
    for f, (types, chk) in schema.items():
        if f not in body:
            if type(None) in types:
                continue
            raise _Bad(f"{kind}: missing field {f!r}")
        val = body[f]
        if not _is(val, types):
            want = "/".join(t.__name__ for t in types)
            raise _Bad(f"{kind}.{f} is {_type_name(val)}, expected {want}")
        if chk is not None:
            _verdict(chk(val, body), f"{kind}.{f}")
    if whole is not None:
        _verdict(whole(body), kind)
    return Envelope(kind=kind, src=src, body=body, version=v)


_EXCEEDS = re.compile(r"^(\d+) exceeds max_(\w+)_len\((\d+)\)")


def decode_envelope(data, expect_kind: str | None = None, sender_name: str = "?") -> Envelope:
    """Unpack and validate one envelope; WireError names ``sender_name``."""
    try:
        return _decode(data, expect_kind)
    except _Bad as e:
        raise WireError(f"frame from {sender_name}: {e}") from None


def _decode(data, expect_kind) -> Envelope:
    if not isinstance(data, (bytes, bytearray, memoryview)):
        raise _Bad(f"expected bytes, got {_type_name(data)}")
    n = len(data)
    if n == 0:
        raise _Bad("empty frame")
    if n > MAX_ENVELOPE_BYTES:
        raise _Bad(f"{n} bytes exceeds the {MAX_ENVELOPE_BYTES}-byte frame limit")
    # No declared length can exceed what is actually there.
    lim = n
    up = msgpack.Unpacker(raw=False, strict_map_key=True, use_list=True,
                          max_buffer_size=MAX_ENVELOPE_BYTES, max_bin_len=lim, max_str_len=lim,
                          max_array_len=min(lim, MAX_ITEMS), max_map_len=min(lim, MAX_ITEMS),
                          max_ext_len=0, ext_hook=_refuse_ext)
    try:
        up.feed(data)
        obj = up.unpack()
    except msgpack.OutOfData:
        raise _Bad("truncated msgpack data") from None
    except _Bad:
        raise
    except msgpack.StackError:
        raise _Bad("msgpack data nested too deeply") from None
    except msgpack.FormatError:
        raise _Bad("malformed msgpack data (reserved byte)") from None
    except (ValueError, TypeError, OverflowError, UnicodeDecodeError) as e:
        msg = str(e) or type(e).__name__
        if "incomplete" in msg:
            raise _Bad("truncated msgpack data") from None
        if "max_ext_len" in msg:
            raise _Bad("msgpack ext types are not allowed") from None
        m = _EXCEEDS.match(msg)
        if m:
            declared, limit = int(m.group(1)), int(m.group(3))
            if limit >= n:
                raise _Bad(f"truncated msgpack data: declared length {declared} exceeds "
                           f"the {n} byte(s) present") from None
            raise _Bad(f"declared {m.group(2)} length {declared} exceeds the limit {limit}") from None
        raise _Bad(f"malformed msgpack data ({msg})") from None
    pos = up.tell()
    if pos != n:
        raise _Bad(f"{n - pos} trailing byte(s) after the frame")
    return _validate(obj, expect_kind)


# ------------------------------------------------------------ numpy arrays
# Plain numeric dtypes only; never object, str or void.
DTYPES = frozenset(
    o + c for o in "<>" for c in ("i2", "i4", "i8", "u2", "u4", "u8", "f2", "f4", "f8",
                                  "c8", "c16")
) | {"|i1", "|u1", "|b1"}


def _dtype_spec(dt: np.dtype):
    if dt.fields is None:
        s = dt.str
        if s not in DTYPES:
            raise ValueError(f"dtype {dt} not allowed on the wire")
        return s
    if dt.isalignedstruct or dt.itemsize != sum(dt.fields[n][0].itemsize for n in dt.names):
        raise ValueError(f"record dtype {dt} has padding; pack it first")
    spec = []
    for name in dt.names:
        sub = dt.fields[name][0]
        base, shape = (sub.subdtype if sub.subdtype else (sub, ()))
        if base.fields is not None or base.str not in DTYPES:
            raise ValueError(f"field {name!r} of dtype {dt}: {base} not allowed on the wire")
        spec.append([name, base.str, list(shape)] if shape else [name, base.str])
    return spec


def _dtype_from_spec(spec) -> np.dtype:
    if type(spec) is str:
        if spec not in DTYPES:
            raise _Bad(f"dtype {spec!r} not allowed")
        return np.dtype(spec)
    if type(spec) is not list or not spec or len(spec) > 256:
        raise _Bad("record dtype must be a non-empty list of fields")
    fields, names = [], set()
    for f in spec:
        if type(f) is not list or len(f) not in (2, 3):
            raise _Bad("record dtype field must be [name, dtype] or [name, dtype, shape]")
        name, code = f[0], f[1]
        if type(name) is not str or not name or name in names or type(code) is not str:
            raise _Bad(f"bad record field name {name!r}")
        if code not in DTYPES:
            raise _Bad(f"field {name!r}: dtype {code!r} not allowed")
        names.add(name)
        if len(f) == 3:
            shp = f[2]
            if (type(shp) is not list or len(shp) > 8
                    or not all(type(x) is int and 0 < x <= 65536 for x in shp)):
                raise _Bad(f"field {name!r}: bad shape {shp!r}")
            fields.append((name, code, tuple(shp)))
        else:
            fields.append((name, code))
    return np.dtype(fields)


def pack_array(a: np.ndarray) -> dict:
    """{"dtype", "shape", "data"} with the raw bytes as msgpack bin."""
    a = np.asarray(a)
    spec = _dtype_spec(a.dtype)
    return {"dtype": spec, "shape": list(a.shape), "data": np.ascontiguousarray(a).tobytes()}


def unpack_array(d, sender_name: str = "?", copy: bool = False) -> np.ndarray:
    """Inverse of pack_array.  Without ``copy`` the result is a read-only
    view of the envelope's bytes (zero-copy)."""
    try:
        if type(d) is not dict or set(d) != {"dtype", "shape", "data"}:
            raise _Bad("array must be a map with exactly dtype, shape, data")
        dt = _dtype_from_spec(d["dtype"])
        shape, data = d["shape"], d["data"]
        if type(shape) is not list or len(shape) > 32 or \
                not all(type(x) is int and 0 <= x <= MAX_ENVELOPE_BYTES for x in shape):
            raise _Bad(f"bad array shape {shape!r:.60}")
        if type(data) is not bytes:
            raise _Bad(f"array data is {_type_name(data)}, not bytes")
        want = math.prod(shape) * dt.itemsize
        if want != len(data):
            raise _Bad(f"array of shape {tuple(shape)} x {dt.itemsize} B needs {want} bytes, "
                       f"got {len(data)}")
    except _Bad as e:
        raise WireError(f"frame from {sender_name}: {e}") from None
    a = np.frombuffer(data, dtype=dt).reshape(shape)
    return a.copy() if copy else a


def _array_check(v, body):
    try:
        unpack_array(v)
    except WireError as e:
        return str(e).split(": ", 1)[1]
    return True
