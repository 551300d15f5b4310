"""The scanline initializer's FIFO state over a VISA node's frame (sec.
3.2; issue 27): beyond the renderer's one-call transcript
(test_xyz_pipeline.py), what a VISA node's frame does with it, from the
node's own timeline (visa.node: kind, start ps, end ps, count,
delivery):

* a batch that arrives while the PCC still draws the one before: the SI
  cannot start its spans before it has arrived;
* a reflectance-map load between two batches (it splits the kernel
  call): the input is held, the SI restarts after the load;
* frame after frame: each frame starts with an empty FIFO and an idle
  SI, so a repeated frame has the same timeline.

Times by hand, with an image bus and banks too fast to stall (the SI,
the FIFO and the PCC alone): t_triangle 20 ns, 4 SI clocks of 20 ns per
scanline (80 ns), 20 ns per pixel, no time to take a span."""
from __future__ import annotations

import numpy as np
import pytest

from mannavisa.config import load_config
from pinutil import rect_pset
from visa import paramset as ps
from visa.node import TL_DRAIN, TL_FCM_INIT, TL_RM_LOAD, TL_TRIANGLES, VisaNode

NS = 1000
RM = 45
NO_STALL = ("visa.t_fb_write=1e-12", "visa.bank_fifo=8", "visa.t_zcompare=0", f"visa.rm_size={RM}")


def cfg(depth):
    return load_config(None, ["display.width=80", "display.height=80", *NO_STALL,
                              f"visa.si_fifo_depth={depth}"])


def stream():
    """A 64 x 8 rectangle (64-pixel spans: the PCC is the slower unit),
    then a one-pixel column of 64 rows (the SI is)."""
    a, b = rect_pset(0, 0, 64, 8), rect_pset(70, 8, 71, 72)
    return {"fields": {k: np.concatenate([a[k], b[k]]) for k in ps.FIELDS}, "side": None, "n": 2}


def frame(node, deliveries, st):
    """deliveries: [(arrival ns, "pset", first set) or (arrival ns, "rm", None)]."""
    arr = np.array([d[0] * NS for d in deliveries], np.int64)     # ticks
    is_rm = np.array([d[1] == "rm" for d in deliveries])
    start = np.array([d[2] or 0 for d in deliveries], np.int64)
    count = np.where(is_rm, 0, 1).astype(np.int64)
    maps = {i: np.full((1, RM, RM), 2000, np.uint16) for i, d in enumerate(deliveries) if d[1] == "rm"}
    node.frame_arrays(arr, is_rm, np.zeros(len(deliveries), np.int64), start, count, [st], maps)
    return node.timeline.copy()


def rows(tl, kinds=(TL_TRIANGLES, TL_RM_LOAD)):
    return [(int(k), int(a) // NS, int(b) // NS, int(c), int(d)) for k, a, b, c, d in tl if k in kinds]


def check_tail(tl, end_ns, node):
    d, z = tl[-2], tl[-1]
    assert d[0] == TL_DRAIN and d[1] == end_ns * NS and d[2] - d[1] == node.r.rgb_stages * 20 * NS
    assert z[0] == TL_FCM_INIT and z[1] == d[2] and z[2] - z[1] == z[3] * 20 * NS


def test_a_late_batch_holds_the_si_back():
    """The column arrives at 9,000 ns, the PCC draws the rectangle until
    100 + 8 x 64 x 20 = 10,340 ns.  The SI starts the column at 9,000 +
    20 and has span i ready at 9,100 + 80 i; the PCC takes one per 20 ns
    until it catches up (span 21, ready at 10,780 > 10,760) and from then
    on waits for the SI: the last span ends at 9,100 + 80 x 63 + 20 =
    14,160 ns (with the SI free to run ahead before the arrival: 11,620)."""
    node = VisaNode(0, "mono", cfg(128), None)
    tl = frame(node, [(0, "pset", 0), (9000, "pset", 1)], stream())
    assert rows(tl) == [(TL_TRIANGLES, 0, 10_340, 1, 0), (TL_TRIANGLES, 10_340, 14_160, 1, 1)]
    check_tail(tl, 14_160, node)


def test_an_rm_load_holds_the_input():
    """Rectangle, then the next frame's map (45 x 45 words, one per 20 ns
    clock: 40,500 ns), then the column, all there at 0.  The load splits
    the kernel call and holds the input: the SI starts the column after
    it, at 50,840 + 20 ns, and the PCC waits for each of its 64 spans:
    50,860 + 64 x 80 + 20 = 56,000 ns."""
    node = VisaNode(0, "mono", cfg(128), None)
    tl = frame(node, [(0, "pset", 0), (0, "rm", None), (0, "pset", 1)], stream())
    assert rows(tl) == [(TL_TRIANGLES, 0, 10_340, 1, 0), (TL_RM_LOAD, 10_340, 50_840, RM * RM, 1),
                        (TL_TRIANGLES, 50_840, 56_000, 1, 2)]
    check_tail(tl, 56_000, node)


@pytest.mark.parametrize("depth", [1, 2, 128])
def test_every_frame_starts_with_an_empty_fifo(depth):
    """The same deliveries three frames running give the same timeline:
    the FIFO (whose entries hold when the PCC took them, up to 15 us into
    the frame before) and the SI's clock start from 0 each frame."""
    node = VisaNode(0, "mono", cfg(depth), None)
    st = stream()
    got = [frame(node, [(0, "pset", 0), (300, "pset", 1)], st) for _ in range(3)]
    assert np.array_equal(got[0], got[1]) and np.array_equal(got[1], got[2])
    end = {1: 15_320, 128: 11_620}.get(depth)          # test_xyz_pipeline's transcript, frame after frame
    if end is not None:
        assert rows(got[2])[-1][2] == end
