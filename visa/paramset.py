"""The VISA parameter set: the packed record one triangle costs on the link.

Paper sec. 3.1 / Figure 3: scanline counts n1, n2, start coordinate, four
edge slope increments, surface slopes dz/dx and dz/dy, start normal and
dN/dx, dN/dy, shading mode, hue, saturation, transparency and frame
buffer control bits.  Two additions, both needed for exact hardware
behaviour and both documented here:

* ``xm``: the start x of the lower short edge.  Without it the lower edge
  would inherit the upper edge's rounding and two triangles sharing that
  edge would crack; with it, every edge's x on every scanline is a
  function of the edge alone (watertight, tests/test_raster.py).
* a 4-byte record header (type, length in words, 16-bit checksum): the
  link carries parameter sets and reflectance-map blocks interleaved, so
  each record says what it is and can be checked on arrival.

Default layout, 96 bytes, little-endian (field: width, format):

====  =======  ======================================================
byte  field    meaning
====  =======  ======================================================
0     rtype    u8  record type (1 = parameter set)
1     rwords   u8  record length in 32-bit words (24)
2     csum     u16 sum of the 16-bit words of bytes 4..95, mod 2^16
4     ctrl     u32 bits 0-2 shading mode (visa.shading), 3-5 RM index (0..7; modes 2-4:
                   the slot's lighting registers, manna.rmplan), 6 frame
                   buffer half (double buffering), 7 z-test enable,
                   8 z-write enable, 9 RGB-write enable, 10 coloured
                   light (three RMs R,G,B at RM index..+2), 11 long edge
                   on the left
8     hue      u16 hue, a full turn = 2^16
10    sat      u8  saturation, 1.0 = 255
11    transp   u8  transparency, 0 opaque .. 255 invisible: the screen-door mask
                   level (visa.screendoor)
12    y0       u16 first scanline (row, 0 = top)
14    n1       u16 scanlines of the upper part
16    n2       u16 scanlines of the lower part
18    xref     i16 reference column of the z and normal planes
20    xl, xr   s15.16 x of the left/right edge on scanline y0
28    xm       s15.16 x of the lower short edge on its first scanline
32    dxlu..   s15.16 x4 edge slope increments: left/right, upper/lower
48    z        s24.7 z at pixel (xref, y0) (centre)
52    dzdx     s24.7
56    dzdy     s24.7
60    n        s1.30 x3 normal at (xref, y0); Gouraud: lightness R,G,B
72    dndx     s1.30 x3
84    dndy     s1.30 x3
====  =======  ======================================================

The ``compact`` layout (72 bytes) narrows normals to s1.14 (16-bit, the
shader's own path width) and drops the header; the ``wide`` layout
(128 bytes) widens z to 64 bits and adds a 16-byte texture extension
(VISA+).  They exist for the bandwidth studies; only ``default`` is what
the paper's system carried.

Textured scenes (visa.texture): each parameter set is followed by a
48-byte texture record (header, texture id, the integer offsets of u
and v, q, s, t and their x and y increments), 96 + 48 = 144 bytes in the
default layout; an untextured scene's parameter sets carry none: 96.
"""
from __future__ import annotations

import numpy as np
from numba import njit

from . import fixedpoint as fx
from .errors import ParamsetError

RTYPE_PARAMSET = 1

# ctrl bits
MODE_MASK = 0x7
RM_SHIFT = 3
BUF_BIT = 1 << 6
ZTEST_BIT = 1 << 7
ZWRITE_BIT = 1 << 8
RGBWRITE_BIT = 1 << 9
COLOURED_BIT = 1 << 10
LONG_LEFT_BIT = 1 << 11

FIELDS = ("ctrl", "hue", "sat", "transp", "y0", "n1", "n2", "xref",
          "xl", "xr", "xm", "dxlu", "dxru", "dxll", "dxrl",
          "z", "dzdx", "dzdy", "n", "dndx", "dndy")

DEFAULT = np.dtype([
    ("rtype", "<u1"), ("rwords", "<u1"), ("csum", "<u2"),
    ("ctrl", "<u4"), ("hue", "<u2"), ("sat", "<u1"), ("transp", "<u1"),
    ("y0", "<u2"), ("n1", "<u2"), ("n2", "<u2"), ("xref", "<i2"),
    ("xl", "<i4"), ("xr", "<i4"), ("xm", "<i4"),
    ("dxlu", "<i4"), ("dxru", "<i4"), ("dxll", "<i4"), ("dxrl", "<i4"),
    ("z", "<i4"), ("dzdx", "<i4"), ("dzdy", "<i4"),
    ("n", "<i4", (3,)), ("dndx", "<i4", (3,)), ("dndy", "<i4", (3,)),
])
assert DEFAULT.itemsize == 96

COMPACT = np.dtype([
    ("ctrl", "<u2"), ("hue", "<u2"), ("sat", "<u1"), ("transp", "<u1"),
    ("y0", "<u2"), ("n1", "<u2"), ("n2", "<u2"), ("xref", "<i2"),
    ("xl", "<i4"), ("xr", "<i4"), ("xm", "<i4"),
    ("dxlu", "<i4"), ("dxru", "<i4"), ("dxll", "<i4"), ("dxrl", "<i4"),
    ("z", "<i4"), ("dzdx", "<i4"), ("dzdy", "<i4"),
    ("n", "<i2", (3,)), ("dndx", "<i2", (3,)), ("dndy", "<i2", (3,)),
])
assert COMPACT.itemsize == 72
COMPACT_N_SHIFT = fx.N_FRAC_BITS - 14   # s1.30 -> s1.14

WIDE = np.dtype([
    ("rtype", "<u1"), ("rwords", "<u1"), ("csum", "<u2"),
    ("ctrl", "<u4"), ("hue", "<u2"), ("sat", "<u1"), ("transp", "<u1"),
    ("y0", "<u2"), ("n1", "<u2"), ("n2", "<u2"), ("xref", "<i2"),
    ("xl", "<i4"), ("xr", "<i4"), ("xm", "<i4"),
    ("dxlu", "<i4"), ("dxru", "<i4"), ("dxll", "<i4"), ("dxrl", "<i4"),
    ("z", "<i8"), ("dzdx", "<i8"), ("dzdy", "<i8"), ("pad", "<u4"),
    ("n", "<i4", (3,)), ("dndx", "<i4", (3,)), ("dndy", "<i4", (3,)),
    ("texture", "<u1", (16,)),
])
assert WIDE.itemsize == 128

LAYOUTS = {"default": DEFAULT, "compact": COMPACT, "wide": WIDE}


def record_size(layout: str = "default") -> int:
    return LAYOUTS[layout].itemsize


def _checksum(raw_u16: np.ndarray) -> np.ndarray:
    return (raw_u16[:, 2:].astype(np.uint32).sum(axis=1) & 0xFFFF).astype(np.uint16)


def pack(fields: dict[str, np.ndarray], layout: str = "default") -> np.ndarray:
    """Canonical int64 field arrays -> packed records (uint8, (N, size)).

    The canonical arrays are already saturated to the default widths by
    setup; narrower layouts round (normals) rather than wrap.
    """
    dt = LAYOUTS[layout]
    n = len(fields["ctrl"])
    rec = np.zeros(n, dt)
    for f in FIELDS:
        v = fields[f]
        if f in ("n", "dndx", "dndy") and layout == "compact":
            v = (v + (1 << (COMPACT_N_SHIFT - 1))) >> COMPACT_N_SHIFT
            v = np.clip(v, -(1 << 15), (1 << 15) - 1)
        rec[f] = v
    if "rtype" in dt.names:
        rec["rtype"] = RTYPE_PARAMSET
        rec["rwords"] = dt.itemsize // 4
        rec["csum"] = _checksum(rec.view(np.uint16).reshape(n, -1)) if n else 0
    return rec.view(np.uint8).reshape(n, dt.itemsize)


def _columns(dt) -> np.ndarray:
    """Per canonical column (FIELDS, vectors flattened): byte offset, width,
    signed, left shift to the canonical scale, aligned to its width."""
    rows = []
    for f in FIELDS:
        sub, off = dt.fields[f][:2]
        base = sub.base if sub.shape else sub
        k = sub.shape[0] if sub.shape else 1
        shift = COMPACT_N_SHIFT if (f in ("n", "dndx", "dndy") and dt is COMPACT) else 0
        for i in range(k):
            o, w = off + i * base.itemsize, base.itemsize
            rows.append((o, w, base.kind == "i", shift, o % w == 0 and dt.itemsize % w == 0))
    return np.array(rows, np.int64)


_COLS = {name: _columns(dt) for name, dt in LAYOUTS.items()}
_VEC = {"n": 18, "dndx": 21, "dndy": 24}        # first column of each vector



@njit(cache=True)
def unpack_records(u8, u16, i16, u32, i32, i64, n, size, cols, header, out, rows):
    """Records (views of one buffer by width) -> out (columns, N) int64;
    returns the first record with a bad header (-2 - k), else the first
    with a bad checksum (k), else -1."""
    bad_header = -1
    bad_sum = -1
    hw = size // 2
    pick = rows.shape[0] > 0
    for k in range(n):
        rk = rows[k] if pick else k
        base = rk * size
        if header and bad_header == -1:
            if u8[base] != RTYPE_PARAMSET or u8[base + 1] != size // 4:
                bad_header = k
            elif bad_sum == -1:
                cs = 0
                for w in range(rk * hw + 2, rk * hw + hw):
                    cs += u16[w]
                if (cs & 0xFFFF) != u16[rk * hw + 1]:
                    bad_sum = k
        for c in range(cols.shape[0]):
            o = base + cols[c, 0]
            w = cols[c, 1]
            if not cols[c, 4]:          # unaligned (compact): byte by byte
                v = np.int64(0)
                for b in range(w):
                    v |= np.int64(u8[o + b]) << (8 * b)
                if cols[c, 2] and w < 8 and (v >> (8 * w - 1)) & 1:
                    v -= np.int64(1) << (8 * w)
            elif w == 4:
                v = np.int64(i32[o >> 2]) if cols[c, 2] else np.int64(u32[o >> 2])
            elif w == 2:
                v = np.int64(i16[o >> 1]) if cols[c, 2] else np.int64(u16[o >> 1])
            elif w == 1:
                v = np.int64(u8[o]) if not cols[c, 2] else np.int64(np.int8(u8[o]))
            else:
                v = i64[o >> 3]
            out[c, k] = v << cols[c, 3]
    if bad_header >= 0:     # header errors first, as unpack() reports them
        return -2 - bad_header
    return bad_sum




def checked_ctrl(buf, layout: str = "default") -> np.ndarray:
    """unpack()'s checks (record header, checksum, where the layout has
    them) and the control words alone (int64), in one numba pass: what a
    receiver validates before it accepts a stream."""
    return _unpack_cols(buf, LAYOUTS[layout], _COLS[layout][:1], True)[0]


_ALL = np.zeros(0, np.int64)


def _unpack_cols(buf, dt, cols, check, rows=None):
    raw = np.frombuffer(memoryview(buf), np.uint8) if not isinstance(buf, np.ndarray) else buf.reshape(-1)
    if raw.size % dt.itemsize:
        raise ParamsetError(f"{raw.size} bytes is not a whole number of {dt.itemsize}-byte parameter sets")
    n = raw.size // dt.itemsize
    if rows is not None:
        rows = np.ascontiguousarray(rows, np.int64)
        if len(rows) and (rows.min() < 0 or rows.max() >= n):
            raise IndexError(f"record index out of 0..{n - 1}")
        n = len(rows)
        if n == 0:
            return np.empty((len(cols), 0), np.int64)
    out = np.empty((len(cols), n), np.int64)
    u8 = np.ascontiguousarray(raw)
    if u8.size % 8:            # the views by width need a multiple of 8 bytes
        u8 = np.concatenate([u8, np.zeros(8 - u8.size % 8, np.uint8)])
    # read-only views whatever the buffer (a wire message's bytes are
    # read-only, a renderer's array is not): numba compiles one signature
    u8 = u8.view()
    u8.flags.writeable = False
    bad = unpack_records(u8, u8.view(np.uint16), u8.view(np.int16), u8.view(np.uint32), u8.view(np.int32),
                         u8.view(np.int64), n, dt.itemsize, cols, bool(check and "rtype" in dt.names), out,
                         _ALL if rows is None else rows)
    if bad <= -2:
        raise ParamsetError(f"parameter set {-2 - bad}: bad record header")
    if bad >= 0:
        raise ParamsetError(f"parameter set {bad}: checksum mismatch")
    return out


def unpack_fast(buf, layout: str = "default", check: bool = True, rows=None) -> dict[str, np.ndarray]:
    """unpack() in one numba pass over the records: the same fields and the
    same errors (the first bad record is named).  rows: unpack only these
    records, in this order (== unpack(records[rows]), without the copy)."""
    dt = LAYOUTS[layout]
    cols = _COLS[layout]
    if not cols[:, 4].all():        # unaligned fields (compact): numpy is faster
        if rows is not None:
            buf = np.asarray(buf).reshape(-1, dt.itemsize)[rows]
        return unpack(buf, layout, check)
    out = _unpack_cols(buf, dt, cols, check, rows)
    f = {name: out[i] for i, name in enumerate(FIELDS[:18])}
    for name, c in _VEC.items():
        f[name] = out[c:c + 3].T
    return f


def unpack(buf, layout: str = "default", check: bool = True) -> dict[str, np.ndarray]:
    """Packed records -> canonical int64 field arrays (s1.30 normals etc.).
    The numpy reference of unpack_fast."""
    dt = LAYOUTS[layout]
    raw = np.frombuffer(memoryview(buf), np.uint8) if not isinstance(buf, np.ndarray) else buf.reshape(-1)
    if raw.size % dt.itemsize:
        raise ParamsetError(f"{raw.size} bytes is not a whole number of {dt.itemsize}-byte parameter sets")
    n = raw.size // dt.itemsize
    rec = np.ascontiguousarray(raw).view(dt)
    if check and "rtype" in dt.names and n:
        bad = (rec["rtype"] != RTYPE_PARAMSET) | (rec["rwords"] != dt.itemsize // 4)
        if bad.any():
            raise ParamsetError(f"parameter set {int(np.argmax(bad))}: bad record header")
        cs = _checksum(np.ascontiguousarray(raw).view(np.uint16).reshape(n, -1))
        badc = cs != rec["csum"]
        if badc.any():
            raise ParamsetError(f"parameter set {int(np.argmax(badc))}: checksum mismatch")
    out = {}
    for f in FIELDS:
        v = rec[f].astype(np.int64)
        if f in ("n", "dndx", "dndy") and layout == "compact":
            v = v << COMPACT_N_SHIFT
        out[f] = v
    return out


def mode_of(ctrl: np.ndarray) -> np.ndarray:
    return ctrl & MODE_MASK
