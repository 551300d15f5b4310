"""The texture unit: texture memory, texel addressing, filtering, bump
mapping and its timing (the paper's sec. 7 next step: "a texture and bump
mapping pipeline which operates in parallel to the existing XYZ and RGB
units").  This module is the plain scalar reference; visa/fast/texture.py
is the numba path the span kernel calls, held to it bit for bit.

Per visible pixel of a textured parameet set, beside the RGB pipeline:

1. the three planes of the texture record (q = normalised 1/w, s = u q,
   t = v q; widths in visa.fixedpoint) are evaluated at the pixel;
2. perspective-correct interpolation divides: u = s / q, v = t / q (u16 of
   the texture, TEX_UV_FRAC_BITS), plus the record's integer offsets.  A
   divide per pixel, not per span with subdivision: the normal shader
   already has a Z-divider working at the pixel clock (xn/zn, yn/zn, sec.
   3.3), so two more quotients of the same kind are the design's own
   means, and a per-pixel divide has no subdivision error at all.  Affine
   interpolation (visa.texture_interp = "affine"): MANNA sets the planes of
   u, v themselves up with q = 1, and the unit skips the divide (it would
   return s unchanged);
3. texel addressing: OBJ's convention, (0, 0) at the image's lower-left
   corner, texel i's centre at (i + 0.5) / w; wrap "repeat" (u mod 1) or
   "clamp" (to the edge texels); filter "nearest" (1 fetch) or "bilinear"
   (the 2x2 texels around the sample point, 4 fetches, 8-bit weights);
4. the colour rule (OpenGL's modulate): each of R, G, B of the shaded
   pixel times the texel's, round(a b / 255);
5. bump mapping (reflectance-map shading only): the height map's central
   differences at the pixel's texel (4 fetches) move the two angle
   indices of the RM address by whole cells (Blinn 1978: the height
   gradient tilts the normal; here in the normal shader's own address, the
   normal's two polar angles, before the RM lookup).  The tilt assumes the
   texture's u axis along the screen's x and v along its -y (the surface's
   tangent frame is not in the parameter set): exact for a surface facing
   the viewer with upright texture, approximate elsewhere.

Texture memory: 32-bit words, one per texel (R, G, B, and a height map's
texels H in the first byte), TEX_BANKS-way interleaved by the texel's
column and row parity (bank (i & 1) + 2 (j & 1) with 4 banks, i & 1 with 2,
one bank with 1): a bilinear 2x2 footprint touches each of 4 banks once.
Timing: a pixel's fetches take max(fetches per bank) x t_texel; where that
exceeds the pipeline clock t_pixel, the pipeline waits the difference (the
texture stall, per-channel stats `texture_stall_s`; `limiting_stage`
names `texture` where it is the largest part of the VISA's busy time).
"""
from __future__ import annotations

import functools
import struct
import zlib
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from . import fixedpoint as fx
from .errors import ParamsetError, TextureError

RTYPE_TEXTURE = 0x15
NO_TEXTURE = 0xFFFF
WRAPS = ("repeat", "clamp")
FILTERS = ("nearest", "bilinear")
WRAP_REPEAT, WRAP_CLAMP = 0, 1
FILTER_NEAREST, FILTER_BILINEAR = 0, 1
CHECKER = "checker"
#: the built-in checker: 64 x 64 texels, 8 x 8 squares, white and a blue grey
CHECKER_SIZE, CHECKER_SQUARE = 64, 8
CHECKER_DARK = (64, 64, 160)

#: The texture record behind a textured parameter set (48 bytes, 12 words):
#:
#: ====  ========  =====================================================
#: byte  field     meaning
#: ====  ========  =====================================================
#: 0     rtype     u8  0x15
#: 1     rwords    u8  12
#: 2     csum      u16 sum of the 16-bit words from byte 4 on, mod 2^16
#: 4     tex       u16 texture id (index into the texture memory's
#:                     descriptors), 0xFFFF: none (an untextured object's
#:                     triangle in a batch of textured ones)
#: 6     pad       u16 0
#: 8     uoff      i16 integer offset added to u after the divide
#: 10    voff      i16 integer offset added to v
#: 12    qst       3 x i32: q (s1.30), s, t (s7.24) at the plane reference
#: 24    dx        3 x i32: their x increments
#: 36    dy        3 x i32: their y increments
#: ====  ========  =====================================================
RECORD = np.dtype([("rtype", "<u1"), ("rwords", "<u1"), ("csum", "<u2"), ("tex", "<u2"),
                   ("pad", "<u2"), ("uoff", "<i2"), ("voff", "<i2"),
                   ("qst", "<i4", (3,)), ("dx", "<i4", (3,)), ("dy", "<i4", (3,))])
assert RECORD.itemsize == 48
RECORD_BYTES = RECORD.itemsize

#: descriptor columns (int64 array (T, DESC_COLS)), one row per texture id
D_COFF, D_CW, D_CH, D_BOFF, D_BW, D_BH, D_WRAP, D_FILTER, D_BUMPK = range(9)
DESC_COLS = 9


# --------------------------------------------------------------------------
# PNG images

def _read_png(path: str) -> np.ndarray:
    """The file's texels, cached by path, size and modification time."""
    try:
        st = Path(path).stat()
        key = (st.st_size, st.st_mtime_ns)
    except OSError:
        key = None
    return _read_png_cached(str(path), key)


@functools.lru_cache(maxsize=64)
def _read_png_cached(path: str, _key) -> np.ndarray:
    p = Path(path)
    try:
        head = p.read_bytes()[:33]
    except OSError as e:
        raise TextureError(f"{path}: cannot read texture: {e.strerror or e}") from None
    if not head.startswith(b"\x89PNG\r\n\x1a\n"):
        raise TextureError(f"{path}: not a PNG file")
    if len(head) >= 24:
        w, h = struct.unpack(">II", head[16:24])
        if w == 0 or h == 0:
            raise TextureError(f"{path}: a {w}x{h} image (a texture needs at least one texel)")
        if w > fx.TEX_MAX_SIZE or h > fx.TEX_MAX_SIZE:
            raise TextureError(f"{path}: {w}x{h} texels, more than {fx.TEX_MAX_SIZE} per side")
    from PIL import Image, UnidentifiedImageError
    try:
        with Image.open(p) as im:
            im.load()
            rgb = np.asarray(im.convert("RGB"), np.uint8)
    except (OSError, UnidentifiedImageError, ValueError, zlib.error, SyntaxError) as e:
        raise TextureError(f"{path}: not a readable PNG ({e})") from None
    if rgb.shape[0] == 0 or rgb.shape[1] == 0:
        raise TextureError(f"{path}: a {rgb.shape[1]}x{rgb.shape[0]} image (a texture needs at least one texel)")
    rgb.flags.writeable = False
    return rgb


def checker() -> np.ndarray:
    """The built-in "checker": (64, 64, 3) uint8, row 0 the image's top."""
    i = np.arange(CHECKER_SIZE) // CHECKER_SQUARE
    odd = (i[:, None] + i[None, :]) & 1
    img = np.where(odd[:, :, None] == 1, np.array(CHECKER_DARK, np.uint8), np.uint8(255))
    return np.ascontiguousarray(img.astype(np.uint8))


def image_of(name: str) -> np.ndarray:
    """A texture's texels (h, w, 3) uint8, row 0 the image's top; TextureError
    for a missing file, a file that is not a PNG, a 0x0 image."""
    return checker() if name == CHECKER else _read_png(str(name))


def height_of(name: str) -> np.ndarray:
    """A height map (h, w) uint8: the PNG's luminance (ITU-R 601 weights,
    integer), row 0 the image's top."""
    rgb = image_of(name).astype(np.int64)
    return ((299 * rgb[:, :, 0] + 587 * rgb[:, :, 1] + 114 * rgb[:, :, 2] + 500) // 1000).astype(np.uint8)


# --------------------------------------------------------------------------
# the scene's textures: ids, descriptors, memory

@dataclass(frozen=True)
class TextureSpec:
    texture: str | None
    bump: str | None
    bump_scale: float
    wrap: str
    filter: str


def object_specs(cfg: dict) -> list[TextureSpec | None]:
    """Per object of the config (the [scene] mesh: one), its texture spec
    or None (untextured)."""
    sc = cfg["scene"]
    objs = sc.get("objects") or [sc]
    out = []
    for o in objs:
        tex, bump = o.get("texture"), o.get("bump")
        if not tex and not bump:
            out.append(None)
            continue
        out.append(TextureSpec(tex or None, bump or None, float(o.get("bump_scale", 1.0)),
                               o.get("texture_wrap", "repeat"), o.get("texture_filter", "nearest")))
    return out


def scene_textures(cfg: dict) -> tuple[list[TextureSpec], list[int]]:
    """The distinct texture specs in first-appearance order (the texture
    ids) and each object's id (NO_TEXTURE: none).  MANNA writes the ids,
    VISA builds its memory from the same list."""
    specs, ids = [], []
    for s in object_specs(cfg):
        if s is None:
            ids.append(NO_TEXTURE)
            continue
        if s not in specs:
            specs.append(s)
        ids.append(specs.index(s))
    return specs, ids


def textured(cfg: dict) -> bool:
    return any(s is not None for s in object_specs(cfg))


def bump_factor(bump_scale: float, rm_size: int) -> int:
    """s15.16 factor: RM cells per unit of central difference (1/255 of
    the height unit).  The normal tilts by bump_scale x dh/dtexel radians
    (h in [0, 1], dh the central difference / 2); a cell is pi / rm_size."""
    k = bump_scale * rm_size / np.pi / (2 * 255.0)
    return int(round(k * (1 << fx.BUMP_K_FRAC_BITS)))


class TextureMemory:
    """The VISA's texture memory: 32-bit words (R, G, B, H), the textures'
    descriptors; built from the config (scene_textures)."""

    def __init__(self, cfg: dict):
        specs, _ = scene_textures(cfg)
        v = cfg["visa"]
        rm_size = int(v["rm_size"])
        self.banks = int(v.get("texture_banks", 4))
        words, desc = [], np.zeros((len(specs), DESC_COLS), np.int64)
        at = 0
        for k, s in enumerate(specs):
            d = desc[k]
            d[D_WRAP] = WRAPS.index(s.wrap)
            d[D_FILTER] = FILTERS.index(s.filter)
            if s.texture:
                img = image_of(s.texture)
                h, w = img.shape[:2]
                wd = np.zeros((h * w, 4), np.uint8)
                wd[:, :3] = img.reshape(-1, 3)
                d[D_COFF], d[D_CW], d[D_CH] = at, w, h
                words.append(wd)
                at += h * w
            else:
                d[D_CW] = 0                   # bump only: the shaded colour unchanged
            if s.bump:
                hm = height_of(s.bump)
                h, w = hm.shape
                wd = np.zeros((h * w, 4), np.uint8)
                wd[:, 3] = hm.reshape(-1)
                d[D_BOFF], d[D_BW], d[D_BH] = at, w, h
                d[D_BUMPK] = bump_factor(s.bump_scale, rm_size)
                words.append(wd)
                at += h * w
        self.words = np.ascontiguousarray(np.concatenate(words) if words else np.zeros((1, 4), np.uint8))
        self.desc = desc
        self.n_words = at
        self.bytes = 4 * at
        cap = int(v.get("texture_memory_kb", 4096)) * 1024
        if self.bytes > cap:
            raise TextureError(f"visa.texture_memory_kb: the scene's textures need {self.bytes} bytes "
                               f"({at} 32-bit texels), the texture memory holds {cap}")


# --------------------------------------------------------------------------
# the scalar reference of the unit's stages

def plane_at(start: int, dx: int, dy: int, x: int, row: int, xref: int, y0: int) -> int:
    """A plane of the record at pixel (x, row): exact integer."""
    return start + (row - y0) * dy + (x - xref) * dx


def divide(s: int, q: int) -> int:
    """u16-fraction coordinate s / q (floor), q clamped to at least 1 LSB
    (rounding can leave q <= 0 only at pixels on a sliver's edge)."""
    return (s << fx.TEX_DIV_SHIFT) // max(q, 1)


def wrap_index(i: int, n: int, mode: int) -> int:
    if mode == WRAP_REPEAT:
        return i % n
    return 0 if i < 0 else (n - 1 if i >= n else i)


def _bank(i: int, j: int, banks: int) -> int:
    if banks >= 4:
        return (i & 1) + 2 * (j & 1)
    if banks == 2:
        return i & 1
    return 0


def sample(words, d, u: int, v: int, banks: int) -> tuple[tuple[int, int, int], list[int]]:
    """Texel colour at (u, v) (16 fraction bits) of descriptor d and the
    banks of its fetches.  Image row = h - 1 - j (v up from the bottom)."""
    w, h, off, wrap = int(d[D_CW]), int(d[D_CH]), int(d[D_COFF]), int(d[D_WRAP])
    U, V = u * w, v * h                      # texel units, 16 fraction bits
    if d[D_FILTER] == FILTER_NEAREST:
        i = wrap_index(U >> fx.TEX_UV_FRAC_BITS, w, wrap)
        j = wrap_index(V >> fx.TEX_UV_FRAC_BITS, h, wrap)
        t = words[off + (h - 1 - j) * w + i]
        return (int(t[0]), int(t[1]), int(t[2])), [_bank(i, j, banks)]
    half = 1 << (fx.TEX_UV_FRAC_BITS - 1)
    U -= half
    V -= half
    sh = fx.TEX_UV_FRAC_BITS - fx.TEX_WEIGHT_BITS
    one = 1 << fx.TEX_WEIGHT_BITS
    fu = (U >> sh) & (one - 1)
    fv = (V >> sh) & (one - 1)
    i0, j0 = U >> fx.TEX_UV_FRAC_BITS, V >> fx.TEX_UV_FRAC_BITS
    acc = [0, 0, 0]
    banks_used = []
    for dj in (0, 1):
        j = wrap_index(j0 + dj, h, wrap)
        wv = fv if dj else one - fv
        for di in (0, 1):
            i = wrap_index(i0 + di, w, wrap)
            wu = fu if di else one - fu
            t = words[off + (h - 1 - j) * w + i]
            for c in range(3):
                acc[c] += int(t[c]) * wu * wv
            banks_used.append(_bank(i, j, banks))
    r = 1 << (2 * fx.TEX_WEIGHT_BITS - 1)
    return tuple((a + r) >> (2 * fx.TEX_WEIGHT_BITS) for a in acc), banks_used


def bump_shift(words, d, u: int, v: int, banks: int) -> tuple[int, int, list[int]]:
    """Cells (d1, d2) the height map's gradient at (u, v) moves the two RM
    angle indices, and the banks of its 4 fetches (nearest texel i, j:
    h(i+1) - h(i-1), h(j+1) - h(j-1), wrapped as the texture)."""
    w, h, off, wrap = int(d[D_BW]), int(d[D_BH]), int(d[D_BOFF]), int(d[D_WRAP])
    i = wrap_index((u * w) >> fx.TEX_UV_FRAC_BITS, w, wrap)
    j = wrap_index((v * h) >> fx.TEX_UV_FRAC_BITS, h, wrap)

    def hgt(ii, jj):
        ii, jj = wrap_index(ii, w, wrap), wrap_index(jj, h, wrap)
        return int(words[off + (h - 1 - jj) * w + ii][3]), _bank(ii, jj, banks)
    a, b0 = hgt(i + 1, j)
    b, b1 = hgt(i - 1, j)
    c, b2 = hgt(i, j + 1)
    e, b3 = hgt(i, j - 1)
    k = int(d[D_BUMPK])
    r = 1 << (fx.BUMP_K_FRAC_BITS - 1)
    return ((a - b) * k + r) >> fx.BUMP_K_FRAC_BITS, ((c - e) * k + r) >> fx.BUMP_K_FRAC_BITS, [b0, b1, b2, b3]


def modulate(c: int, t: int) -> int:
    """OpenGL's modulate for 8-bit channels: round(c t / 255)."""
    return (2 * c * t + 255) // 510


def fetch_time(bank_list, banks: int, t_texel: int) -> int:
    """ps the texture memory needs for one pixel's fetches: the busiest
    bank's count x t_texel."""
    cnt = [0] * max(banks, 1)
    for b in bank_list:
        cnt[b] += 1
    return max(cnt) * t_texel


# --------------------------------------------------------------------------
# texture records (what MANNA appends, what VISA checks)

def split(ext: np.ndarray):
    """Texture record bytes (M, 48) -> (tex id (M,), offsets (M, 2), planes
    (M, 3, 3): [start, dx, dy] x [q, s, t]) as int64; checks the header."""
    ext = np.ascontiguousarray(ext, np.uint8)
    n, size = ext.shape
    if size != RECORD_BYTES:
        raise ParamsetError(f"{size}-byte texture record, expected {RECORD_BYTES}")
    rec = ext.view(RECORD).reshape(n)
    if n:
        bad = (rec["rtype"] != RTYPE_TEXTURE) | (rec["rwords"] != RECORD_BYTES // 4)
        if bad.any():
            raise ParamsetError(f"texture record {int(np.argmax(bad))}: bad record header")
        cs = ext.view(np.uint16).reshape(n, -1)[:, 2:].astype(np.uint32).sum(axis=1) & 0xFFFF
        badc = cs != rec["csum"]
        if badc.any():
            raise ParamsetError(f"texture record {int(np.argmax(badc))}: checksum mismatch")
    tex = rec["tex"].astype(np.int64)
    tex = np.where(tex == NO_TEXTURE, -1, tex)
    off = np.stack([rec["uoff"], rec["voff"]], axis=1).astype(np.int64)
    planes = np.stack([rec["qst"], rec["dx"], rec["dy"]], axis=1).astype(np.int64)
    return np.ascontiguousarray(tex), np.ascontiguousarray(off), np.ascontiguousarray(planes)


def fields_of(ext: np.ndarray) -> dict:
    """The texture records as parameter-set fields: tex_id (M,), tex_off
    (M, 2), tex_planes (M, 3, 3), int64 (split, checked)."""
    tid, off, planes = split(ext)
    return {"tex_id": tid, "tex_off": off, "tex_planes": planes}


def is_texture_ext(ext) -> bool:
    """Extension bytes (M, E) are texture records (by size and first type byte)."""
    return ext is not None and ext.ndim == 2 and ext.shape[1] == RECORD_BYTES and (
        ext.shape[0] == 0 or int(ext[0, 0]) == RTYPE_TEXTURE)


def pixel(words, desc, tid: int, planes, uoff: int, voff: int, x: int, row: int, xref: int, y0: int,
          affine: bool, bump: bool, banks: int, t_texel: int):
    """The unit at one pixel: (r, g, b, d1, d2, fetches, ps).  r, g, b:
    the texel colour (255s for a bump-only texture); d1, d2: RM cells of
    the bump tilt (0 unless bump); ps: the texture memory's time."""
    pl = [[int(planes[a][b]) for b in range(3)] for a in range(3)]
    s = plane_at(pl[0][1], pl[1][1], pl[2][1], x, row, xref, y0)
    t = plane_at(pl[0][2], pl[1][2], pl[2][2], x, row, xref, y0)
    if affine:
        u = (s << fx.TEX_DIV_SHIFT) >> fx.TEX_Q_FRAC_BITS
        v = (t << fx.TEX_DIV_SHIFT) >> fx.TEX_Q_FRAC_BITS
    else:
        q = plane_at(pl[0][0], pl[1][0], pl[2][0], x, row, xref, y0)
        u, v = divide(s, q), divide(t, q)
    u += int(uoff) << fx.TEX_UV_FRAC_BITS
    v += int(voff) << fx.TEX_UV_FRAC_BITS
    d = desc[tid]
    rgb, used = (255, 255, 255), []
    if d[D_CW] > 0:
        rgb, used = sample(words, d, u, v, banks)
    d1 = d2 = 0
    if bump and d[D_BW] > 0:
        d1, d2, b = bump_shift(words, d, u, v, banks)
        used = used + b
    return rgb[0], rgb[1], rgb[2], d1, d2, len(used), fetch_time(used, banks, t_texel)
