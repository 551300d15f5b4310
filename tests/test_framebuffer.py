"""Frame buffer (paper sec. 6, Figures 9, 10): bank interleaving A..H (even
lines A B C D ..., odd lines E F G H A ...), the plain sequence, the write
bandwidth the interleaving buys, and double buffering (video shows the
finished frame while the next one is drawn)."""
from __future__ import annotations

import numpy as np
import pytest

from conftest import area2_sub, small_cfg, window_triangles
from manna.setup import setup
from visa.framebuffer import BANK_NAMES, BANKS, FrameBuffer, bank_of, line_sequence
from visa.reference import ReferenceVisa
from visa.renderer import FastVisa

W, H = 64, 48


def test_figure_10_sequences():
    assert line_sequence(0, 10) == "ABCDEFGHAB"
    assert line_sequence(1, 10) == "EFGHABCDEF"
    for y in range(0, 12, 2):
        assert line_sequence(y, 20) == "ABCDEFGHABCDEFGHABCD"
        assert line_sequence(y + 1, 20) == "EFGHABCDEFGHABCDEFGH"
    for y in range(6):
        assert line_sequence(y, 12, "plain") == "ABCDEFGHABCD"
    assert BANK_NAMES == "ABCDEFGH" and BANKS == 8


def test_bank_of_vectorised_and_block_properties():
    y, x = np.mgrid[0:H, 0:W]
    b = bank_of(x, y)
    assert b.shape == (H, W) and b.min() == 0 and b.max() == 7
    # vertically adjacent pixels are four banks apart
    assert ((b[1:] - b[:-1]) % 8 == 4).all()
    # any 8 consecutive pixels of a line, and any 4 x 2 block, use all 8 banks
    for yy in range(0, H - 1, 5):
        for xx in range(0, W - 8, 3):
            assert len(set(b[yy, xx:xx + 8].tolist())) == 8
            assert len(set(b[yy:yy + 2, xx:xx + 4].ravel().tolist())) == 8
    p = bank_of(x, y, "plain")
    assert (p == x % 8).all()
    assert int(bank_of(13, 7)) == (13 + 4) % 8


def test_framebuffer_halves():
    fb = FrameBuffer(4, 3, (10, 20, 30))
    assert fb.front == 0 and fb.back == 1
    assert (fb.image() == (10, 20, 30)).all()
    fb.color[fb.back, 5] = (1, 2, 3)
    assert (fb.image() == (10, 20, 30)).all()          # not shown yet
    fb.swap()
    assert fb.front == 1 and tuple(fb.image()[1, 1]) == (1, 2, 3)
    fb.clear_back()                                     # clears half 0, not the shown one
    assert tuple(fb.image()[1, 1]) == (1, 2, 3)
    assert (fb.image(0) == (10, 20, 30)).all()


def rect_paramsets(x0, y0, x1, y1, level=0.6, buffer_half=0, depth=0.5):
    s = 256
    t = np.array([[[x0 * s, y0 * s], [x1 * s, y0 * s], [x1 * s, y1 * s]],
                  [[x0 * s, y0 * s], [x1 * s, y1 * s], [x0 * s, y1 * s]]], np.int64)
    flip = area2_sub(t) > 0
    t[flip] = t[flip][:, ::-1]
    packed, keep, _ = setup(window_triangles(t, depth), np.full((2, 3, 3), level), width=W, height=H,
                            mode="gouraud", hue_deg=0.0, saturation=0.0, buffer_half=buffer_half)
    assert len(keep) == 2
    return packed


def test_double_buffering_shows_the_finished_frame():
    cfg = small_cfg("display.background=[0.0, 0.0, 0.2]", width=W, height=H)
    vr = FastVisa(cfg)
    bg = np.array([0, 0, 51], np.uint8)
    assert (vr.image() == bg).all()
    # frame 0: a rectangle on the left
    vr.begin_frame()
    vr.render(rect_paramsets(2, 2, 20, 20))
    assert (vr.image() == bg).all(), "drawing shows before the frame is finished"
    vr.end_frame()
    f0 = vr.image().copy()
    assert (f0[5, 5] != bg).any() and (f0[30, 40] == bg).all()
    # frame 1 is drawn while frame 0 is shown, unchanged, byte for byte
    vr.begin_frame()
    vr.render(rect_paramsets(30, 25, 60, 45, level=0.9))
    assert np.array_equal(vr.image(), f0)
    vr.end_frame()
    f1 = vr.image().copy()
    assert (f1[5, 5] == bg).all(), "frame 0 leaks into frame 1"
    assert (f1[30, 40] != bg).any()
    # frame 2 goes into the half frame 0 used: cleared first
    vr.begin_frame()
    assert np.array_equal(vr.image(), f1)
    vr.render(rect_paramsets(40, 2, 50, 10))
    vr.end_frame()
    f2 = vr.image()
    assert (f2[5, 5] == bg).all() and (f2[30, 40] == bg).all() and (f2[5, 45] != bg).any()


@pytest.mark.parametrize("half", [0, 1])
def test_parameter_set_buffer_bit_follows_the_drawing_half(half):
    """The FB control bit of the parameter set is set by the renderer to the
    half being drawn: whatever the host put there, video never shows a
    half-drawn frame."""
    cfg = small_cfg(width=W, height=H)
    vr = FastVisa(cfg)
    for fr in range(3):
        vr.begin_frame()
        before = vr.image().copy()
        vr.render(rect_paramsets(4 + 10 * fr, 4, 14 + 10 * fr, 30, buffer_half=half))
        assert np.array_equal(vr.image(), before)
        vr.end_frame()
        assert (vr.image()[10, 6 + 10 * fr] != 0).any()


def test_interleaving_buys_the_write_bandwidth():
    """A full-screen fill runs close to the image-bus rate (one write per
    25 ns, 40 M pixels/s), the even-odd sequence no slower than the plain
    one; a one-pixel-wide column hits one bank per pixel in the plain
    sequence and alternates two in even-odd, so it stalls about half as
    long.  The reference's timing model agrees to the picosecond."""
    res = {}
    for seq in ("even-odd", "plain"):
        for fifo in (1, 4):
            cfg = small_cfg(f"visa.bank_sequence={seq}", f"visa.bank_fifo={fifo}", width=W, height=H)
            for name, ps_ in (("full", rect_paramsets(0, 0, W, H)), ("column", rect_paramsets(30, 0, 31, H))):
                for cls in (FastVisa, ReferenceVisa):
                    r = cls(cfg)
                    r.begin_frame()
                    t = r.render(ps_)
                    st = r.end_frame()
                    res[seq, fifo, name, cls.__name__] = (t, st["fb_stall_s"], st["pixels_written"])
    for key in [k for k in res if k[3] == "FastVisa"]:
        assert res[key] == res[key[:3] + ("ReferenceVisa",)], key
    bus = W * H * 25_000                       # ps
    t_eo, _, n_full = res["even-odd", 4, "full", "FastVisa"]
    t_plain = res["plain", 4, "full", "FastVisa"][0]
    assert n_full == W * H
    assert bus <= t_eo <= 1.08 * bus
    assert t_eo <= t_plain
    _, stall_eo, n_col = res["even-odd", 1, "column", "FastVisa"]
    _, stall_plain, _ = res["plain", 1, "column", "FastVisa"]
    assert n_col == H
    assert stall_plain > 1.5 * stall_eo > 0
    # plain, one write in flight per bank: each write waits for the previous
    # one (200 ns busy, 25 ns after it was issued)
    assert stall_plain == pytest.approx((H - 1) * 175e-9, rel=0.05)
