"""The rendering processor's span loop (numba, cache=True): one call
renders a batch of parameter sets through the same stages as the scalar
references, bit for bit, and advances the VISA timing model.  Every
shading mode is a branch of the one loop (visa.shading); the stage order
inside it is the hardware's: PCC z, Z-filter, RGB pipeline, HLS->RGB
table, frame-buffer bank write.

Timing model (integer picoseconds, so every figure is exact and repeats;
sec. 3.2, 5, 6; every constant's provenance: docs/models.md):
    XYZ pipeline, two units with a FIFO between them (sec. 3.2):
    SI   per parameter set: waits for its batch (gate), then t_triangle
         (swap of the double-buffered initialising registers); per
         scanline: t_si (Algorithm 1's four steps, si_clocks_per_scanline
         x t_pixel); a span with pixels then enters the FIFO, waiting for
         a free entry (si_fifo_depth entries; one frees when the PCC takes
         it);
    PCC  takes the next span when it has one and is done with the last
         (+ t_scanline), then t_pixel per pixel (20 ns: 50 MHz clock);
    Z-filter: a pixel whose FCM entry equals FC needs the z-memory read
         and comparison, + t_zcompare; a stale entry takes the fast FC
         path (sec. 5);
    a visible pixel's write waits for the image bus, which takes one write
    per t_fb_write (25 ns: 40 M pixels/s, sec. 6), then goes to its bank's
    controller, which holds up to D writes (in service + queued, [visa]
    bank_fifo); each write keeps the bank busy t_bank = 8 x t_fb_write
    (8 banks, 25 ns displacement = 200 ns); a write to a full controller
    stalls the pipeline (the PCC and everything behind it; the SI runs on
    until the FIFO is full).
    The VISA clock t is the PCC's (the write stage's, one fixed latency
    behind it); the RGB pipeline's 20-stage drain is charged once per frame
    (visa.renderer end_frame).
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit

from .. import fixedpoint as fx
from ..screendoor import level, screened
from ..shading import MODE_FAST_PHONG, MODE_GOURAUD, MODE_PHONG, MODE_RM
from .framebuffer import bank_write
from .methods import lightness12, phong_pixel, spec_lookup
from .normal_shader import at_least, cell_miss, path16
from .scanline import lower_part_edges, span_ends, z_index
from .texture import modulate, tex_pixel

ZN_MIN = fx.ZN_MIN
RM_ONE = fx.RM_ONE
G_SHIFT = fx.N_FRAC_BITS - fx.RM_BITS   # Gouraud lightness s1.30 -> u0.12
FP_FRAC = fx.FP_FRAC_BITS
POLAR_PATH_FRAC = fx.POLAR_PATH_FRAC_BITS

# counter slots
C_PIXELS, C_WRITTEN, C_ZCMP, C_ZSKIP, C_HIDDEN, C_SCANLINES, C_STALL_PS, C_TRIS, C_IDLE_PS, \
    C_SCREENED, C_TEXELS, C_TEX_STALL_PS = range(12)
N_COUNTERS = 12


# ---- the control word of a parameter set (visa.paramset ctrl bits)
@njit(cache=True, inline="always")
def ctrl_bits(c):
    """(mode, RM index, FB half, coloured, long left edge, z test, z write,
    RGB write); coloured light takes RM memories rmi..rmi+2, so rmi <= 5."""
    mode = c & 7
    rmi = (c >> 3) & 7
    coloured = (c >> 10) & 1
    if coloured and rmi > 5:
        rmi = 5
    return (mode, rmi, (c >> 6) & 1, coloured, (c >> 11) & 1, (c >> 7) & 1, (c >> 8) & 1,
            (c >> 9) & 1)


@njit(cache=True)
def render_batch(ctrl, y0a, n1a, n2a, xrefa, xla, xra, xma, dxlua, dxrua, dxlla, dxrla,
                 za, dzdxa, dzdya, na, dndxa, dndya, colour,
                 width, x0, y0, x1, y1, zmem, fcm, fc, color,
                 rms, atan_tab, rm_size, atan_bits, hls,
                 side, lights, lcols, mat, local_viewer, hues, sats, coef, vdir, spec,
                 bank_plain, t_tri, t_scan, t_pix, t_fbw, t_bank, bank_ring, bank_head, bank_last,
                 t_now, counters, rm_touch, zn_k, gate, runs, centre_hi,
                 t_si, t_zc, si_ring, si_state, shade, transp,
                 tex_id, tex_off, tex_planes, tex_words, tex_desc, tex_affine, tex_banks, t_texel):
    """Render parameter sets [0, len(ctrl)); returns the VISA time (ps).

    width: the frame buffer's row pitch (full-display addresses: the bank
    interleave is the region's own).  [x0, x1) x [y0, y1): the region drawn
    (a sort-first tile, or the display), checked by the caller to lie in
    the display; the SI steps every scanline, only the region's pixels
    reach the PCC.

    Per mode: rms, atan_tab, rm_touch, zn_k, runs (reflectance map); side
    (phong: one (3, 9) record per parameter set); coef (fast Phong: (N, L,
    2, 6) s3.28 coefficients), vdir (polar angle: (N, 3) view vectors) and
    spec (both).  Arrays a batch's modes do not read may be empty stand-ins.
    gate[k]: arrival (ps) of the batch whose first parameter set is k, or
    -1; waiting for it is counted in counters[C_IDLE_PS].  On return such
    a gate[k] holds the time (ps) the PCC reached it, the end of the work
    before the batch, so the caller sees each batch's wait and start.
    si_ring: when the PCC took each FIFO entry (ps), si_state: [SI clock,
    ring head], both carried across calls.  shade False: timing only (the
    RGB pipeline's colour and the frame-buffer colour write are skipped;
    visibility, counters and every time are the same).  transp: each
    parameter set's transparency byte (visa.screendoor: the pixels its
    mask removes are neither z-tested nor written).
    Texture unit (visa.texture; visa.fast.texture): tex_id[k] the texture
    id of parameter set k, or -1 (untextured); tex_off (N, 2), tex_planes
    (N, 3, 3) its record; tex_words, tex_desc the texture memory; a
    textured visible pixel's fetches take their time beside the pixel
    clock, the excess over t_pix stalls the pipeline (C_TEX_STALL_PS).
    A batch without textures passes tex_id None: numba prunes the texture
    branches from that specialisation at compile time (`tex_id is None`
    on an argument typed none), so the untextured kernel is the one
    without the unit, not one that tests for it at every pixel."""
    t = t_now                # the PCC's clock
    si_t = si_state[0]       # the SI's clock
    si_hd = si_state[1]
    fifo_n = si_ring.shape[0]
    # cell cache of the two angles: (sign, cell, key run [lo, hi)); valid
    # across pixels, spans and triangles, as it depends on a / zn alone
    atan_flat = atan_tab.reshape(-1)
    nkeys = atan_flat.shape[0]
    centre = rm_size // 2
    s1c, p1c, lo1, hi1 = -1, 0, 0, 0
    s2c, p2c, lo2, hi2 = -1, 0, 0, 0
    rgb = np.zeros(3, np.int64)
    # modes 3 and 4: the lighting model's terms and the lightness sum
    ka, kd = mat[0], mat[1]
    dgain = 1.0 if kd > 0 else 0.0
    nl = lights.shape[0]
    lum = np.zeros(3)
    pscale = math.pi / (1 << POLAR_PATH_FRAC)
    fscale = 1.0 / (1 << FP_FRAC)
    # fast-Phong state per light and function (0 diffuse, 1 specular):
    # row values B (x' coefficient), C (constant), dC; pixel f, df
    ncoef = coef.shape[1]
    rb = np.zeros((ncoef, 2), np.int64)
    rc = np.zeros((ncoef, 2), np.int64)
    rdc = np.zeros((ncoef, 2), np.int64)
    pf = np.zeros((ncoef, 2), np.int64)
    pdf = np.zeros((ncoef, 2), np.int64)
    vx, vy, vz = 0.0, 0.0, 1.0
    fp_x = 0
    # counters kept in locals (registers), written back once
    c_pix = 0
    c_wr = 0
    c_zcmp = 0
    c_zskip = 0
    c_hid = 0
    c_scan = 0
    c_stall = 0
    c_door = 0
    c_texel = 0
    c_tstall = 0
    bcount = np.zeros(4, np.int64)
    tr, tg, tb, bd1, bd2 = 255, 255, 255, 0, 0
    for k in range(ctrl.shape[0]):
        mode, rmi, half, coloured, long_left, ztest, zwrite, rgbwrite = ctrl_bits(ctrl[k])
        col = colour[k]
        g = gate[k]
        if g >= 0:
            gate[k] = t
        if g > t:            # the batch has not arrived yet: the PCC has nothing
            counters[C_IDLE_PS] += g - t
            t = g
        if g > si_t:
            si_t = g
        si_t += t_tri        # SI: the initialising registers swap
        xl = xla[k]
        xr = xra[k]
        dxl = dxlua[k]
        dxr = dxrua[k]
        xref = xrefa[k]
        row = y0a[k]
        zm = za[k]
        dzdx = dzdxa[k]
        nm0, nm1, nm2 = na[k, 0], na[k, 1], na[k, 2]
        dnx0, dnx1, dnx2 = dndxa[k, 0], dndxa[k, 1], dndxa[k, 2]
        door = level(transp[k])      # screen-door mask level 0..16
        tid = -1
        if tex_id is not None:
            tid = tex_id[k]
        fast_phong = mode == MODE_FAST_PHONG
        if fast_phong:
            for l in range(ncoef):
                for q in range(2):
                    rb[l, q] = coef[k, l, q, 1]
                    rc[l, q] = coef[k, l, q, 0]
                    rdc[l, q] = coef[k, l, q, 2] + coef[k, l, q, 5]
        elif mode > MODE_FAST_PHONG:
            vx, vy, vz = vdir[k, 0], vdir[k, 1], vdir[k, 2]
        for part in range(2):
            if part == 0:
                count = n1a[k]
            else:
                count = n2a[k]
                xl, xr, dxl, dxr = lower_part_edges(long_left, xl, xr, dxl, dxr, xma[k], dxrla[k], dxlla[k])
            for _ in range(count):
                a, b = span_ends(xl, xr, row, x0, y0, x1, y1)
                si_t += t_si         # SI: Algorithm 1's four steps
                c_scan += 1
                if a < b:
                    # the span waits for a free FIFO entry, the PCC for the span
                    if si_ring[si_hd] > si_t:
                        si_t = si_ring[si_hd]
                    if si_t > t:
                        t = si_t
                    si_ring[si_hd] = t
                    si_hd += 1
                    if si_hd == fifo_n:
                        si_hd = 0
                    t += t_scan
                    # step 3 of Algorithms 1/2: start values at x = a
                    d0 = a - xref
                    z = zm + d0 * dzdx
                    v0 = nm0 + d0 * dnx0
                    v1 = nm1 + d0 * dnx1
                    v2 = nm2 + d0 * dnx2
                    if fast_phong:
                        for l in range(ncoef):
                            for q in range(2):
                                c3 = coef[k, l, q, 3]
                                pf[l, q] = rc[l, q] + d0 * rb[l, q] + d0 * d0 * c3
                                pdf[l, q] = rb[l, q] + (2 * d0 + 1) * c3
                        fp_x = a          # the pixel pf, pdf hold
                    base = row * width
                    for x in range(a, b):
                        t += t_pix
                        c_pix += 1
                        p = base + x
                        zi = z_index(z)
                        visible = True
                        if door and screened(door, x, row):
                            visible = False         # screen door: no z, no colour
                            c_door += 1
                        elif ztest:
                            if fcm[p] != fc:
                                c_zskip += 1
                            else:
                                c_zcmp += 1
                                t += t_zc        # z-memory read and compare
                                if zi >= zmem[p]:
                                    visible = False
                        if visible:
                            if zwrite:
                                zmem[p] = zi
                                fcm[p] = fc
                            if tex_id is not None:
                                if tid >= 0:
                                    # the texture unit, beside the RGB pipeline
                                    tr, tg, tb, bd1, bd2, nf, tps = tex_pixel(
                                        tex_words, tex_desc, tid, tex_planes[k], tex_off[k, 0], tex_off[k, 1],
                                        x, row, xref, y0a[k], tex_affine, mode == MODE_RM, tex_banks,
                                        t_texel, bcount)
                                    c_texel += nf
                                    if tps > t_pix:
                                        t += tps - t_pix
                                        c_tstall += tps - t_pix
                            if shade:
                                if mode == MODE_RM:
                                    xn = path16(v0)
                                    yn = path16(v1)
                                    zn = path16(v2)
                                    # rim clamp: the larger quotient stays within
                                    # the edge cell, keeping the ratio xn : yn
                                    ax = xn if xn >= 0 else -xn
                                    ay = yn if yn >= 0 else -yn
                                    zlo = ((ax if ax > ay else ay) * zn_k) >> 16
                                    if zlo < ZN_MIN:
                                        zlo = ZN_MIN
                                    if zn < zlo:
                                        zn = zlo
                                    # the two angles' cache checks stay written out: as one
                                    # inline function passing the cache state they cost 1.6x
                                    sg = 1 if xn < 0 else 0
                                    if not (sg == s1c and (lo1 < 0 or at_least(ax, zn, lo1, atan_bits))
                                            and (hi1 >= nkeys or not at_least(ax, zn, hi1, atan_bits))):
                                        p1c, lo1, hi1 = cell_miss(ax, zn, atan_flat, atan_bits, runs,
                                                                  centre_hi, centre)
                                        s1c = sg
                                    i1 = rm_size - 1 - p1c if sg else p1c
                                    sg = 1 if yn < 0 else 0
                                    if not (sg == s2c and (lo2 < 0 or at_least(ay, zn, lo2, atan_bits))
                                            and (hi2 >= nkeys or not at_least(ay, zn, hi2, atan_bits))):
                                        p2c, lo2, hi2 = cell_miss(ay, zn, atan_flat, atan_bits, runs,
                                                                  centre_hi, centre)
                                        s2c = sg
                                    i2 = rm_size - 1 - p2c if sg else p2c
                                    if tex_id is not None:
                                        if tid >= 0:
                                            # bump: the height gradient tilts the two
                                            # angles (visa.texture), whole RM cells
                                            i1 = min(max(i1 - bd1, 0), rm_size - 1)
                                            i2 = min(max(i2 - bd2, 0), rm_size - 1)
                                    rm_touch[i2, i1] = 1     # cells a lazy RM must fill
                                    if coloured:
                                        cr = hls[col, min(rms[rmi, i2, i1], RM_ONE), 0]
                                        cg = hls[col, min(rms[rmi + 1, i2, i1], RM_ONE), 1]
                                        cb = hls[col, min(rms[rmi + 2, i2, i1], RM_ONE), 2]
                                    else:
                                        lv = min(rms[rmi, i2, i1], RM_ONE)   # 12-bit entries
                                        cr = hls[col, lv, 0]
                                        cg = hls[col, lv, 1]
                                        cb = hls[col, lv, 2]
                                elif mode == MODE_GOURAUD:
                                    for ch in range(3):
                                        acc = v0 if ch == 0 else (v1 if ch == 1 else v2)
                                        lv = (acc + (1 << (G_SHIFT - 1))) >> G_SHIFT
                                        if lv < 0:
                                            lv = 0
                                        elif lv > RM_ONE:
                                            lv = RM_ONE
                                        rgb[ch] = hls[col, lv, ch]
                                    cr, cg, cb = rgb[0], rgb[1], rgb[2]
                                elif mode == MODE_PHONG:
                                    phong_pixel(x + 0.5, row + 0.5, side[k], lights, lcols, mat,
                                                local_viewer, hues[k], sats[k], rgb)
                                    cr, cg, cb = rgb[0], rgb[1], rgb[2]
                                else:
                                    # modes 3 and 4: the lighting model per pixel,
                                    # a 12-bit lightness through the HLS->RGB table
                                    lum[0] = ka
                                    lum[1] = ka
                                    lum[2] = ka
                                    if fast_phong:
                                        # the per-pixel forward differences, caught up
                                        # here: the same additions as at every pixel,
                                        # kept off the other modes' pixels
                                        while fp_x < x:
                                            for l in range(ncoef):
                                                for q in range(2):
                                                    pf[l, q] += pdf[l, q]
                                                    pdf[l, q] += 2 * coef[k, l, q, 3]
                                            fp_x += 1
                                        for l in range(nl):
                                            dv = pf[l, 0]
                                            tl = 0.0
                                            if dv > 0:
                                                tl = dgain * dv * fscale + spec_lookup(pf[l, 1], spec)
                                            for ch in range(3):
                                                lum[ch] += tl * lcols[l, ch]
                                    else:
                                        th = path16(v0) * pscale
                                        ph = path16(v1) * pscale
                                        st_ = math.sin(th)
                                        nx = st_ * math.sin(ph)
                                        ny = math.cos(th)
                                        nz = st_ * math.cos(ph)
                                        for l in range(nl):
                                            dx, dy, dz = lights[l, 0], lights[l, 1], lights[l, 2]
                                            ndl = nx * dx + ny * dy + nz * dz
                                            if ndl > 0.0:
                                                rv = ((2.0 * ndl * nx - dx) * vx + (2.0 * ndl * ny - dy) * vy
                                                      + (2.0 * ndl * nz - dz) * vz)
                                                tl = kd * ndl
                                                if rv > 0.0:
                                                    ri = int(math.floor(rv * (1 << FP_FRAC) + 0.5))
                                                    tl += spec_lookup(ri, spec)
                                                for ch in range(3):
                                                    lum[ch] += tl * lcols[l, ch]
                                    if coloured:
                                        for ch in range(3):
                                            rgb[ch] = hls[col, lightness12(lum[ch]), ch]
                                    else:
                                        lv = lightness12(lum[0])
                                        for ch in range(3):
                                            rgb[ch] = hls[col, lv, ch]
                                    cr, cg, cb = rgb[0], rgb[1], rgb[2]
                                if tex_id is not None:
                                    if tid >= 0:      # OpenGL's modulate
                                        cr = modulate(cr, tr)
                                        cg = modulate(cg, tg)
                                        cb = modulate(cb, tb)
                                if rgbwrite:
                                    color[half, p, 0] = cr
                                    color[half, p, 1] = cg
                                    color[half, p, 2] = cb
                            t, stall = bank_write(x, row, t, bank_plain, t_fbw, t_bank,
                                                  bank_ring, bank_head, bank_last)
                            c_stall += stall
                            c_wr += 1
                        else:
                            c_hid += 1
                        z += dzdx
                        v0 += dnx0
                        v1 += dnx1
                        v2 += dnx2
                # SI step 4: step the edges and the plane references
                xl += dxl
                xr += dxr
                zm += dzdya[k]
                nm0 += dndya[k, 0]
                nm1 += dndya[k, 1]
                nm2 += dndya[k, 2]
                row += 1
                if fast_phong:
                    for l in range(ncoef):
                        for q in range(2):
                            rb[l, q] += coef[k, l, q, 4]
                            rc[l, q] += rdc[l, q]
                            rdc[l, q] += 2 * coef[k, l, q, 5]
    counters[C_TRIS] += ctrl.shape[0]
    counters[C_PIXELS] += c_pix
    counters[C_WRITTEN] += c_wr
    counters[C_ZCMP] += c_zcmp
    counters[C_ZSKIP] += c_zskip
    counters[C_HIDDEN] += c_hid
    counters[C_SCANLINES] += c_scan
    counters[C_STALL_PS] += c_stall
    counters[C_SCREENED] += c_door
    counters[C_TEXELS] += c_texel
    counters[C_TEX_STALL_PS] += c_tstall
    si_state[0] = si_t
    si_state[1] = si_hd
    return t
