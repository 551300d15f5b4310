"""The Z-filter (frame counter memory, paper sec. 5, Figure 8) gives exactly
the visibility of a conventional 24-bit LESS z-buffer cleared to 2^24 - 1
every frame, over hundreds of frames with the frame counter wrapping, for
the scalar ZFilter and for the fast path (FastVisa)."""
from __future__ import annotations

import numpy as np
import pytest

from conftest import area2_sub, small_cfg, window_triangles
from manna.setup import setup
from visa import fixedpoint as fx
from visa import paramset as ps
from visa.hls import table_row
from visa.renderer import FastVisa
from visa.scanline import pixel_coordinate_calculator
from visa.zfilter import ZFilter

W, H = 32, 24
FRAMES = 600

# pixels (scalar test) / triangles (fast path) come back after these many
# frames: around 2^bits the frame counter has wrapped to the same value
PERIODS = {8: (1, 1, 2, 3, 7, 254, 255, 256, 257, 300),
           2: (1, 1, 2, 3, 4, 5, 7, 8, 9),
           1: (1, 2, 3)}


def test_segments_and_start_state():
    assert fx.fcm_segments(8) == 255 and fx.fcm_segments(2) == 3
    zf = ZFilter(W, H, 2)
    assert zf.fc == 1 and not zf.fcm.any() and (zf.zmem == fx.Z_CLEAR).all()
    sizes = [zf.segment_size(k) for k in range(3)]
    assert sum(sizes) == W * H and max(sizes) - min(sizes) <= 1
    # Figure 8: segments re-initialised in turn, FC counts 1 2 3 0 1 ...
    fcs, written = [], []
    for _ in range(6):
        fcs.append(zf.fc)
        k = zf.next_segment
        a, b = zf.bounds[k], zf.bounds[k + 1]
        assert zf.end_frame() == b - a
        assert (zf.fcm[a:b] == fcs[-1]).all()
        written.append(k)
    assert fcs == [1, 2, 3, 0, 1, 2] and written == [0, 1, 2, 0, 1, 2]


@pytest.mark.parametrize("bits", [8, 2, 1])
def test_scalar_zfilter_equals_zbuffer(bits):
    rng = np.random.default_rng(100 + bits)
    zf = ZFilter(W, H, bits)
    npix = W * H
    periods = np.array(PERIODS[bits])[rng.integers(0, len(PERIODS[bits]), npix)]
    phase = rng.integers(0, 1 << 30, npix) % periods
    last_z = np.zeros(npix, np.int64)
    zbuf = np.empty(npix, np.int64)
    stale_writes = compares = 0
    for f in range(FRAMES):
        assert not (zf.fcm == zf.fc).any(), f"frame {f}: FC {zf.fc} found in the FCM"
        zbuf[:] = fx.Z_CLEAR
        # the scheduled pixels, each with a z *behind* its previous one: a
        # stale entry mistaken for a current one would hide the fragment
        due = np.nonzero((f % periods) == phase)[0]
        frags = [(int(p), int(last_z[p] + rng.integers(1, 1000))) for p in due]
        for p, z in frags:
            last_z[p] = z if z < fx.Z_FAR - 2000 else 0
        # plus overlapping random fragments with random z, ties included
        # (only in the upper half: the lower half keeps its scheduled pixels
        # untouched for up to 300 frames, across the FC wraparound)
        hot = rng.integers(0, npix // 2, rng.integers(0, 150))
        frags += [(int(p), int(z)) for p, z in zip(hot, rng.integers(0, 64, len(hot)) * 4096)]
        order = rng.permutation(len(frags))
        touched = set()
        s0, c0 = zf.skipped, zf.comparisons
        for i in order:
            p, z = frags[i]
            want = z < zbuf[p]
            if want:
                zbuf[p] = z
            if p not in touched:
                stale_writes += 1
                touched.add(p)
            else:
                compares += 1
            assert zf.test_and_write(p, z) == want, f"frame {f}: pixel {p} z {z}"
        assert zf.skipped - s0 == len(touched)
        assert zf.comparisons - c0 == len(frags) - len(touched)
        idx = np.fromiter(touched, np.int64, len(touched))
        assert (zf.zmem[idx] == zbuf[idx]).all()
        assert (zf.fcm[idx] == zf.fc).all()
        zf.end_frame()
    assert zf.skipped == stale_writes and zf.comparisons == compares
    assert compares > 5000 and stale_writes > 10000
    assert zf.fc == (1 + FRAMES) % (1 << bits)


def test_without_segment_reinit_the_filter_would_fail():
    """The test above can fail: skipping the FCM re-initialisation lets an
    entry written 2^bits frames ago pass for a current one."""
    zf = ZFilter(4, 1, 2)
    zf.test_and_write(0, 100)
    for _ in range(4):
        zf.fc = (zf.fc + 1) & 3          # FC advanced, no segment re-init
    assert zf.fcm[0] == zf.fc
    assert zf.test_and_write(0, 200) is False   # a z-buffer cleared to 2^24-1 shows it


#: fast-path scene: (frequent periods, rare periods around 2^bits)
FAST_PERIODS = {8: ((1, 1, 1, 1, 2, 3, 7), (255, 256, 257)),
                2: ((1, 1, 1, 2, 3), (4, 5, 7, 8, 9))}


def moving_triangles(rng, f, bits):
    """The triangles of frame f.  Frequent ones roam the left half of the
    frame; rare ones (periods around 2^bits) sit in their own band of the
    right half, whose pixels so go untouched across the FC wraparound.
    Random depth per vertex; some coplanar ones share a depth (ties: the
    first one wins)."""
    frequent, rare = FAST_PERIODS[bits]
    tris, depths, ids = [], [], []
    for k, per in enumerate(frequent + rare):
        if f % per != (k * 7) % per:
            continue
        if k < len(frequent):
            r = 4.0 + (k % 3) * 2.0
            cx = (k * 5.3 + f * (0.37 + 0.05 * k)) % (W // 2 + 6 - r) - 6
            cy = (k * 3.1 + f * (0.23 + 0.03 * k)) % (H + 8) - 4
        else:
            band = H / len(rare)
            r = min(3.5, 0.5 * band + 0.3)
            cx, cy = 0.75 * W, (k - len(frequent) + 0.5) * band
        a = rng.uniform(0, 2 * np.pi) + np.array([0.0, 2.1, 4.2]) + rng.uniform(-0.3, 0.3, 3)
        pts = np.stack([cx + r * np.cos(a), cy + r * np.sin(a)], -1)
        tris.append(np.rint(pts * fx.SUBPIXEL).astype(np.int64))
        depths.append(rng.uniform(0.0, 1.0, 3) if k % 3 else np.full(3, 0.25 + 0.5 * (f % 2)))
        ids.append(k)
    return tris, depths, ids


@pytest.mark.parametrize("bits", [8, 2])
def test_fast_path_zfilter_equals_zbuffer(bits):
    rng = np.random.default_rng(7 + bits)
    cfg = small_cfg("visa.shading=gouraud", f"visa.fcm_bits={bits}", "display.background=[0, 0, 0]",
                    width=W, height=H)
    vr = FastVisa(cfg)
    periods = sum(FAST_PERIODS[bits], ())
    hues = [(k * 65536) // len(periods) for k in range(len(periods))]
    colours = np.array([table_row(h, 255)[2048] for h in hues])
    assert len({tuple(c) for c in colours}) == len(periods)
    totals = {"skipped": 0, "cmp": 0}
    for f in range(FRAMES):
        assert not (vr.zf.fcm == vr.zf.fc).any(), f"frame {f}"
        tris, depths, ids = moving_triangles(rng, f, bits)
        expect_img = np.zeros((H, W, 3), np.uint8)
        zbuf = np.full(W * H, fx.Z_CLEAR, np.int64)
        touched = set()
        n_frag = n_vis = 0
        vr.begin_frame()
        if tris:
            t = np.array(tris)
            flip = area2_sub(t) > 0
            t[flip] = t[flip][:, ::-1]
            win = window_triangles(t)
            win[:, :, 2] = np.array(depths)
            packed, keep, _ = setup(win, np.full((len(t), 3, 3), 0.5), width=W, height=H,
                                    mode="gouraud", hue_deg=0.0, saturation=1.0)
            fl = ps.unpack(packed)
            fl["hue"] = np.array([hues[ids[i]] for i in keep], np.int64)
            # the conventional z-buffer, fed by the scalar PCC
            for k, src in enumerate(keep.tolist()):
                p = {n: (tuple(int(c) for c in fl[n][k]) if fl[n].ndim > 1 else int(fl[n][k]))
                     for n in ps.FIELDS}
                for x, y, z in pixel_coordinate_calculator(p, W):
                    q = y * W + x
                    n_frag += 1
                    touched.add(q)
                    if z < zbuf[q]:
                        zbuf[q] = z
                        n_vis += 1
                        expect_img[y, x] = colours[ids[src]]
            vr.render(None, fields=fl)
        st = vr.end_frame()
        assert np.array_equal(vr.image(), expect_img), \
            f"frame {f}: {int((vr.image() != expect_img).any(-1).sum())} pixels differ"
        idx = np.fromiter(touched, np.int64, len(touched))
        assert (vr.zf.zmem[idx] == zbuf[idx]).all()
        assert st["pixels_generated"] == n_frag
        assert st["z_comparisons_skipped"] == len(touched), f"frame {f}"
        assert st["z_comparisons"] == n_frag - len(touched)
        assert st["pixels_written"] == n_vis and st["pixels_hidden"] == n_frag - n_vis
        totals["skipped"] += st["z_comparisons_skipped"]
        totals["cmp"] += st["z_comparisons"]
    assert vr.zf.fc == (1 + FRAMES) % (1 << bits)
    assert totals["cmp"] > 1000 and totals["skipped"] > 5000
