"""Plain-Python scalar reference of the VISA rendering processor.

This is the executable specification the fused fast path (visa.fast.kernel via
visa.renderer.FastVisa) is held against, bit for bit.  It does nothing
clever: it chains the scalar stage references one pixel at a time, in the
hardware's order,

    parameter set (visa.paramset.unpack), extension record (visa.extension)
    -> scanline initializer + pixel coordinate calculator (visa.scanline)
    -> Z-filter (visa.zfilter.ZFilter.test_and_write)
    -> normal vector initializer + shader, Z-divider, arctan tables and
       reflectance-map address (visa.normal_shader)
       | Gouraud: lightness straight from the interpolated accumulators
       | Phong: float64 shading at the pixel centre (written here, on its own)
       | fast Phong: the quantised quadratic of the extension record
       |   evaluated directly at the pixel's offset (no forward differences)
       | polar angle: the normal rebuilt from theta/pi, phi/pi on the 16-bit
       |   path, the lighting model with the record's view vector
    -> HLS->RGB table row (visa.hls.table_row)
    -> frame-buffer bank write (visa.framebuffer.bank_of) and timing model
       (the SI, its FIFO and the PCC as two clocks, sec. 3.2: visa.fast.kernel).

Fast Phong and polar angle share the SPEC table (visa.extension.spec_table)
and end in a 12-bit lightness (coloured light: one per channel).

Per-pixel Python loops: use small frames only (tests, 64x48 .. 320x256).
"""
from __future__ import annotations

import math

import numpy as np

from . import extension
from . import fixedpoint as fx
from . import paramset as ps
from . import texture
from .framebuffer import BANKS, FrameBuffer, bank_of
from .hls import table_row
from .normal_shader import atan_table, normal_initializer, path16, rm_address
from .screendoor import level, screened
from .scanline import check_region, pixel_coordinate_calculator, scanline_initializer
from .shading import EXTENDED_MODES, MODE_FAST_PHONG, MODE_GOURAUD, MODE_PHONG, MODE_POLAR, MODE_RM
from .zfilter import ZFilter

RM_SLOTS = 8
from simtime import to_seconds, to_ticks
#: Gouraud: the RGB pipeline carries lightness R, G, B as s1.30; the HLS
#: table is addressed by its top 12 fraction bits, rounded, clamped.
GOURAUD_SHIFT = fx.N_FRAC_BITS - fx.RM_BITS

COUNTER_KEYS = ("parameter_sets", "scanlines", "pixels_generated", "pixels_written",
                "pixels_hidden", "pixels_screened", "z_comparisons", "z_comparisons_skipped",
                "texels_fetched")


def gouraud_level(acc: int) -> int:
    """s1.30 lightness accumulator -> 12-bit HLS table address."""
    lv = (acc + (1 << (GOURAUD_SHIFT - 1))) >> GOURAUD_SHIFT
    return min(max(lv, 0), fx.RM_ONE)


def lightness12(v: float) -> int:
    """Float lightness (modes 3, 4) -> 12-bit HLS table address, clamped."""
    return 0 if v <= 0.0 else fx.RM_ONE if v >= 1.0 else int(math.floor(v * fx.RM_ONE + 0.5))


def spec_read(r: int, spec) -> float:
    """SPEC table at round(r 2^SPEC_BITS) of an s.28 value r, clamped to
    t in [0, 1]."""
    sh = fx.FP_FRAC_BITS - fx.SPEC_BITS
    return spec[min(max((r + (1 << (sh - 1))) >> sh, 0), 1 << fx.SPEC_BITS)]


def fast_phong_lightness(coef, xp: int, yp: int, lcols, mat, spec) -> list[float]:
    """Fast Phong (mode 3) at integer offset (x', y') from the reference
    pixel: per light the quantised quadratics f = c0 + c1 x' + c2 y' +
    c3 x'^2 + c4 x'y' + c5 y'^2 (s3.28, exact in integers), d diffuse and r
    specular; where d > 0: kd-gain d + SPEC[r].  Returns L = ka + sum per
    channel."""
    ka, kd = float(mat[0]), float(mat[1])
    gain = 1.0 if kd > 0 else 0.0       # kd is folded into d (manna.extend)
    lum = [ka, ka, ka]
    for l, col in enumerate(lcols):
        d, r = (c[0] + c[1] * xp + c[2] * yp + c[3] * xp * xp + c[4] * xp * yp + c[5] * yp * yp
                for c in (coef[l][0], coef[l][1]))
        if d > 0:
            t = gain * d * (1.0 / (1 << fx.FP_FRAC_BITS)) + spec_read(r, spec)
            lum = [lum[c] + t * float(col[c]) for c in range(3)]
    return lum


def polar_lightness(n_acc, v, lights, lcols, mat, spec) -> list[float]:
    """Polar angle (mode 4): theta/pi, phi/pi from the 16-bit path of the
    first two accumulators; n = (sin th sin ph, cos th, sin th cos ph);
    where N.L > 0: kd N.L + SPEC[R.V] (R.V > 0, quantised to s.28 first),
    V the extension record's view vector.  Returns L = ka + sum per channel."""
    scale = math.pi / (1 << fx.POLAR_PATH_FRAC_BITS)
    th, ph = path16(n_acc[0]) * scale, path16(n_acc[1]) * scale
    n = (math.sin(th) * math.sin(ph), math.cos(th), math.sin(th) * math.cos(ph))

    def specular(rv):
        return spec_read(int(math.floor(rv * (1 << fx.FP_FRAC_BITS) + 0.5)), spec) if rv > 0.0 else 0.0
    return lighting_model(n, v, lights, lcols, float(mat[0]), float(mat[1]), specular)


def lighting_model(n, v, lights, lcols, ka: float, kd: float, specular) -> list[float]:
    """L_c = ka + sum over lights with N.L > 0 of (kd N.L + specular(R.V))
    color_c (unclamped), R = 2 (N.L) N - L."""
    out = [ka, ka, ka]
    for d, col in zip(lights, lcols):
        ndl = n[0] * d[0] + n[1] * d[1] + n[2] * d[2]
        if ndl > 0.0:
            r = [2.0 * ndl * n[c] - d[c] for c in range(3)]
            t = kd * ndl + specular(r[0] * v[0] + r[1] * v[1] + r[2] * v[2])
            out = [out[c] + t * float(col[c]) for c in range(3)]
    return out


def _hls_value(n1: float, n2: float, h: float) -> float:
    h = h % 360.0
    if h < 60.0:
        return n1 + (n2 - n1) * h / 60.0
    if h < 180.0:
        return n2
    if h < 240.0:
        return n1 + (n2 - n1) * (240.0 - h) / 60.0
    return n1


def _u8(v: float) -> int:
    return 0 if v <= 0.0 else 255 if v >= 1.0 else int(math.floor(v * 255.0 + 0.5))


def phong_pixel(xc: float, yc: float, sd, lights, lcols, mat, local_viewer: bool,
                hue: float, sat: float) -> tuple[int, int, int]:
    """Float64 Phong at the pixel centre (xc, yc) of one triangle.

    sd: (3, 9) per vertex x, y (window, px), 1/w, eye position, eye normal
    (manna.setup.phong_side_data).  Screen barycentrics, made perspective
    correct with 1/w; normal renormalised; V = -P/|P| (local viewer) or +z;
    L_c = ka + sum color_c (kd N.L + ks max(R.V, 0)^n) (N.L > 0 only;
    0^0 = 1), clamped to [0, 1]; then HLS (hue deg, sat 0..1) -> RGB, 8 bits."""
    (x0, y0), (x1, y1), (x2, y2) = ((float(sd[i][0]), float(sd[i][1])) for i in range(3))
    area = (x1 - x0) * (y2 - y0) - (x2 - x0) * (y1 - y0)
    b1 = ((xc - x0) * (y2 - y0) - (x2 - x0) * (yc - y0)) / area
    b2 = ((x1 - x0) * (yc - y0) - (xc - x0) * (y1 - y0)) / area
    w = [(1.0 - b1 - b2) * sd[0][2], b1 * sd[1][2], b2 * sd[2][2]]
    s = w[0] + w[1] + w[2]
    w = [wi / s for wi in w]

    def lerp(col):
        return [sum(w[i] * float(sd[i][col + c]) for i in range(3)) for c in range(3)]

    n = lerp(6)
    ln = math.sqrt(n[0] ** 2 + n[1] ** 2 + n[2] ** 2)
    if ln > 0.0:
        n = [c / ln for c in n]
    if local_viewer:
        p = lerp(3)
        lp = math.sqrt(p[0] ** 2 + p[1] ** 2 + p[2] ** 2)
        v = [-c / lp for c in p]
    else:
        v = [0.0, 0.0, 1.0]
    ka, kd, ks, shin = (float(m) for m in mat)

    def specular(rv):
        if rv > 0.0:
            return ks * rv ** shin
        return ks if shin == 0.0 else 0.0        # the convention max(R.V, 0)^0 = 1
    out = lighting_model(n, v, lights, lcols, ka, kd, specular)
    rgb = []
    for c in range(3):
        lv = min(max(out[c], 0.0), 1.0)
        if sat == 0.0:
            rgb.append(_u8(lv))
            continue
        m2 = lv * (1.0 + sat) if lv <= 0.5 else lv + sat - lv * sat
        m1 = 2.0 * lv - m2
        hc = (hue + 120.0, hue, hue - 120.0)[c]
        rgb.append(_u8(_hls_value(m1, m2, hc)))
    return tuple(rgb)


class ReferenceVisa:
    """Same host interface as visa.renderer.FastVisa: load_rm,
    begin_frame, render(packed, side), end_frame() -> stats, image()."""

    def __init__(self, cfg: dict, lighting=None):
        d, v = cfg["display"], cfg["visa"]
        self.width, self.height = int(d["width"]), int(d["height"])
        bg = np.rint(np.asarray(d["background"], np.float64) * 255).astype(np.uint8)
        self.fb = FrameBuffer(self.width, self.height, bg)
        self.zf = ZFilter(self.width, self.height, int(v["fcm_bits"]))
        self.rm_size = int(v["rm_size"])
        self.atan_bits = int(v["atan_bits"])
        self.atan_tab = atan_table(self.rm_size, self.atan_bits)
        self.rms = np.zeros((RM_SLOTS, self.rm_size, self.rm_size), np.uint16)
        self.layout = v["paramset_layout"]
        self.local_viewer = bool(v["local_viewer"])
        self.sequence = v["bank_sequence"]
        self.t_tri = to_ticks(float(v["t_triangle"]))
        self.t_scan = to_ticks(float(v["t_scanline"]))
        self.t_pix = to_ticks(float(v["t_pixel"]))
        self.t_fbw = to_ticks(float(v["t_fb_write"]))
        self.t_bank = BANKS * self.t_fbw
        self.bus_free = 0
        # per bank: completion times of the writes its controller holds
        self.bank_fifo = int(v.get("bank_fifo", 1))
        self.bank_queue = [[0] * self.bank_fifo for _ in range(BANKS)]
        self.bank_head = [0] * BANKS
        self.bank_free = [0] * BANKS
        # SI -> FIFO -> PCC (sec. 3.2): the SI's clock, when the PCC took
        # each FIFO entry; the Z-filter's z-memory path; the RGB stages
        self.t_si = int(v["si_clocks_per_scanline"]) * self.t_pix
        self.si_t = 0
        self.si_taken = [0] * int(v["si_fifo_depth"])
        self.si_head = 0
        self.t_zc = to_ticks(float(v["t_zcompare"]))
        self.rgb_stages = int(v["rgb_stages"])
        self.lights, self.lcols, self.mat = [], [], [0.0, 0.0, 0.0, 0.0]
        if lighting is not None:
            self.lights = [list(map(float, r)) for r in lighting.dirs]
            self.lcols = [list(map(float, r)) for r in lighting.colors]
            self.mat = [float(m) for m in lighting.material]
        self._rows: dict[tuple[int, int], np.ndarray] = {}
        self.region = (0, 0, self.width, self.height)    # the scissor (set_region)
        self.t = 0
        self.stall_ps = 0
        self.rm_entries_loaded = 0
        self.counts = dict.fromkeys(COUNTER_KEYS, 0)
        self.frame = 0
        # the texture unit (visa.texture)
        self.tex = texture.TextureMemory(cfg)
        self.tex_affine = v.get("texture_interp", "perspective") == "affine"
        self.t_texel = to_ticks(float(v.get("t_texel", v["t_pixel"])))
        self.tex_stall_ps = 0

    # -- host interface -------------------------------------------------
    def set_region(self, x0: int, y0: int, x1: int, y1: int):
        """Draw only [x0, x1) x [y0, y1) (FastVisa.set_region)."""
        self.region = check_region(self.width, self.height, x0, y0, x1, y1)

    def load_rm(self, slot: int, maps: np.ndarray):
        self.rms[slot:slot + maps.shape[0]] = maps
        self.rm_entries_loaded += int(maps.size)

    def begin_frame(self):
        self.fb.clear_back()

    @property
    def zmem(self) -> np.ndarray:
        return self.zf.zmem.reshape(self.height, self.width)

    def image(self) -> np.ndarray:
        return self.fb.image()

    def render(self, packed, side=None, fields=None) -> int:
        """Packed rows (modes 3/4: each parameter set followed by its
        extension record) or fields (the extension bytes in fields["ext"]);
        returns the batch's VISA time in ps."""
        tex = None
        if fields is not None:
            f, ext = fields, fields.get("ext")
            if "tex_id" in fields:
                tex = (fields["tex_id"], fields["tex_off"], fields["tex_planes"])
        else:
            base, ext = extension.split_records(packed, self.layout)
            f = ps.unpack(base, self.layout)
            if texture.is_texture_ext(ext):
                tex, ext = texture.split(ext), None
        if ext is not None and len(f["ctrl"]):
            ext = np.asarray(ext, np.uint8).reshape(len(f["ctrl"]), -1)
        t0 = self.t
        for k in range(len(f["ctrl"])):
            p = {name: (tuple(int(c) for c in f[name][k]) if f[name].ndim > 1 else int(f[name][k]))
                 for name in ps.FIELDS}
            tx = None
            if tex is not None and tex[0][k] >= 0:
                tx = (int(tex[0][k]), int(tex[1][k][0]), int(tex[1][k][1]), tex[2][k].tolist())
            self._triangle(p, None if side is None else side[k], self._ext(p, ext, k), tx)
        return self.t - t0

    def _ext(self, p: dict, ext, k: int):
        """Set k's extension record: coefficients (L, 2, 6) as Python ints
        (fast Phong), the view vector (polar angle), or None."""
        mode = p["ctrl"] & ps.MODE_MASK
        if mode not in EXTENDED_MODES:
            return None
        if ext is None:
            raise ValueError(f"mode {mode} parameter set {k} without its extension record")
        rec = extension.unpack_ext(ext[k:k + 1], mode)[0]
        if mode == MODE_POLAR:
            return [float(c) for c in rec]
        if rec.shape[0] != max(len(self.lights), 1):
            raise ValueError(f"fast-Phong extension for {rec.shape[0]} light(s), "
                             f"the frame has {len(self.lights)}")
        return rec.tolist()

    def end_frame(self) -> dict:
        drain = self.rgb_stages * self.t_pix
        self.t += drain
        init_entries = self.zf.end_frame()
        self.t += init_entries * self.t_pix
        self.si_t = self.t
        self.fb.swap()
        st = dict(self.counts)
        st.update({"fb_stall_s": to_seconds(self.stall_ps), "texture_stall_s": to_seconds(self.tex_stall_ps),
                   "fcm_init_entries": init_entries,
                   "fcm_init_s": to_seconds(init_entries * self.t_pix), "pipeline_drain_s": to_seconds(drain),
                   "rm_entries_loaded": self.rm_entries_loaded})
        self.counts = dict.fromkeys(COUNTER_KEYS, 0)
        self.stall_ps = 0
        self.tex_stall_ps = 0
        self.rm_entries_loaded = 0
        self.frame += 1
        return st

    # -- one parameter set ------------------------------------------------
    def _hls_row(self, hue: int, sat: int) -> np.ndarray:
        key = (hue, sat)
        if key not in self._rows:
            self._rows[key] = table_row(hue, sat)
        return self._rows[key]

    def _triangle(self, p: dict, sd, ext=None, tx=None):
        ctrl = p["ctrl"]
        mode = ctrl & ps.MODE_MASK
        rmi = (ctrl >> ps.RM_SHIFT) & 7
        coloured = bool(ctrl & ps.COLOURED_BIT)
        if coloured:
            rmi = min(rmi, RM_SLOTS - 3)     # R, G, B maps at rmi..rmi+2
        ztest, zwrite = bool(ctrl & ps.ZTEST_BIT), bool(ctrl & ps.ZWRITE_BIT)
        # RGB-write enable clear: the frame-buffer cycle still happens (same
        # timing and counts) with the colour lanes masked
        rgb_write = bool(ctrl & ps.RGBWRITE_BIT)
        row_rgb = self._hls_row(p["hue"], p["sat"])
        half = self.fb.back      # the renderer always draws into the back half
        self.si_t += self.t_tri
        self.counts["parameter_sets"] += 1
        W = self.width
        # The XYZ pipeline (SI -> FIFO -> PCC) and the RGB pipeline (normal
        # initializer -> shader) run side by side on the same spans.
        H = self.height
        pcc = pixel_coordinate_calculator(p, W, height=H, region=self.region)
        door = level(p["transp"])    # screen-door mask (visa.screendoor)
        spans = scanline_initializer(p, W, H, self.region)
        for row, a, b, n_start in normal_initializer(p, spans):
            self.si_t += self.t_si
            self.counts["scanlines"] += 1
            if a < b:
                self._fifo()
            n = list(n_start)
            for x in range(a, b):
                px, py, z = next(pcc)
                assert (px, py) == (x, row), "XYZ and RGB pipelines out of step"
                self.t += self.t_pix
                self.counts["pixels_generated"] += 1
                # a pixel the screen door removes is neither z-tested nor written
                if door and screened(door, x, row):
                    self.counts["pixels_screened"] += 1
                    self.counts["pixels_hidden"] += 1
                elif self._z_test(row * W + x, z, ztest, zwrite):
                    tpix = None
                    if tx is not None:       # the texture unit, beside the RGB pipeline
                        tpix = texture.pixel(self.tex.words, self.tex.desc, tx[0], tx[3], tx[1], tx[2],
                                             x, row, p["xref"], p["y0"], self.tex_affine,
                                             mode == MODE_RM, self.tex.banks, self.t_texel)
                        self.counts["texels_fetched"] += tpix[5]
                        if tpix[6] > self.t_pix:
                            self.t += tpix[6] - self.t_pix
                            self.tex_stall_ps += tpix[6] - self.t_pix
                    rgb = self._shade(mode, n, rmi, coloured, row_rgb, x, row, sd, p, ext,
                                      None if tpix is None else tpix[3:5])
                    if tpix is not None:     # OpenGL's modulate
                        rgb = [texture.modulate(int(rgb[c]), tpix[c]) for c in range(3)]
                    if rgb_write:
                        self.fb.color[half, row * W + x] = rgb
                    self._bank_write(x, row)
                    self.counts["pixels_written"] += 1
                else:
                    self.counts["pixels_hidden"] += 1
                n = [n[c] + p["dndx"][c] for c in range(3)]
        assert next(pcc, None) is None

    def _fifo(self):
        """A span enters the SI -> PCC FIFO when an entry is free (the PCC
        took the one D spans back); the PCC takes it when done with the
        last one."""
        h = self.si_head
        self.si_t = max(self.si_t, self.si_taken[h])
        self.t = max(self.t, self.si_t)
        self.si_taken[h] = self.t
        self.si_head = (h + 1) % len(self.si_taken)
        self.t += self.t_scan

    def _z_test(self, pix: int, z: int, ztest: bool, zwrite: bool) -> bool:
        zf = self.zf
        if ztest and zwrite:
            c0, s0 = zf.comparisons, zf.skipped
            vis = zf.test_and_write(pix, z)
            self.t += (zf.comparisons - c0) * self.t_zc
            self.counts["z_comparisons"] += zf.comparisons - c0
            self.counts["z_comparisons_skipped"] += zf.skipped - s0
            return vis
        vis = True
        if ztest:
            if zf.fcm[pix] != zf.fc:
                self.counts["z_comparisons_skipped"] += 1
            else:
                self.counts["z_comparisons"] += 1
                self.t += self.t_zc
                vis = z < int(zf.zmem[pix])
        if vis and zwrite:
            zf.zmem[pix] = z
            zf.fcm[pix] = zf.fc
        return vis

    def _shade(self, mode, n, rmi, coloured, row_rgb, x, row, sd, p, ext, bump=None):
        if mode == MODE_RM:
            j, i = rm_address(n, self.atan_tab, self.rm_size, self.atan_bits)
            if bump is not None:     # the bump tilt of the two angles, whole cells
                i = min(max(i - bump[0], 0), self.rm_size - 1)
                j = min(max(j - bump[1], 0), self.rm_size - 1)
            # 12-bit entries: a larger word reads as full lightness
            if coloured:
                return [row_rgb[min(int(self.rms[rmi + c, j, i]), fx.RM_ONE), c] for c in range(3)]
            return row_rgb[min(int(self.rms[rmi, j, i]), fx.RM_ONE)]
        if mode == MODE_GOURAUD:
            return [row_rgb[gouraud_level(n[c]), c] for c in range(3)]
        if mode == MODE_PHONG:
            return phong_pixel(x + 0.5, row + 0.5, sd, self.lights, self.lcols, self.mat,
                               self.local_viewer, p["hue"] * 360.0 / 65536.0, p["sat"] / 255.0)
        spec = extension.spec_table(self.mat[2], self.mat[3])
        if mode == MODE_FAST_PHONG:
            lum = fast_phong_lightness(ext, x - p["xref"], row - p["y0"], self.lcols, self.mat, spec)
        elif mode == MODE_POLAR:
            lum = polar_lightness(n, ext, self.lights, self.lcols, self.mat, spec)
        else:
            raise ValueError(f"shading mode {mode}: not a shading method")
        if coloured:
            return [row_rgb[lightness12(lum[c]), c] for c in range(3)]
        return row_rgb[lightness12(lum[0])]

    def _bank_write(self, x: int, row: int):
        """The image bus takes one write per t_fb_write; the bank's
        controller holds bank_fifo writes, each keeping the bank busy
        t_bank = 8 t_fb_write.  A write waits for the bus, then, finding
        its controller full, stalls the pipeline until the oldest write
        there completes."""
        if self.bus_free > self.t:
            self.stall_ps += self.bus_free - self.t
            self.t = self.bus_free
        self.bus_free = self.t + self.t_fbw
        bk = int(bank_of(x, row, self.sequence))
        q, h = self.bank_queue[bk], self.bank_head[bk]
        if q[h] > self.t:
            self.stall_ps += q[h] - self.t
            self.t = q[h]
        start = max(self.t, self.bank_free[bk])
        self.bank_free[bk] = q[h] = start + self.t_bank
        self.bank_head[bk] = (h + 1) % self.bank_fifo


def render_reference(cfg: dict, fields_per_frame, sides_per_frame=None, rms=None, lighting=None):
    """Convenience: render a list of frames (each a fields dict from
    visa.paramset.unpack); returns (images, zmems, stats) per frame."""
    ref = ReferenceVisa(cfg, lighting)
    if rms is not None:
        ref.load_rm(0, rms)
    images, zmems, stats = [], [], []
    for i, f in enumerate(fields_per_frame):
        ref.begin_frame()
        ref.render(None, None if sides_per_frame is None else sides_per_frame[i], fields=f)
        stats.append(ref.end_frame())
        images.append(ref.image().copy())
        zmems.append(ref.zmem.copy())
    return images, zmems, stats
