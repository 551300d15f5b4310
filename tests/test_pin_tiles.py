"""Tiles (system.decomposition = "tiles", sort-first), pinned at the
region boundaries (issue 27).

A node sends a triangle to every region its bounding box, grown by one
pixel each way, meets (manna.node.overlaps): the boundary of that rule
by hand, exactly on and a sub-pixel step past it; then hand-placed
triangles on a 64 x 48 screen in 2 x 2 tiles (regions split at x = 32
and y = 24), some ending inside the one-pixel band before a region,
some just before the band, one on the centre: the sets each tile's VISA
gets, `architecture.overlap` and the composed image (as one VISA draws
it) are all known by hand.
"""
from __future__ import annotations

import numpy as np
import pytest

import pinutil as P
from manna.node import overlaps

STEP = 1.0 / 256          # one sub-pixel step


def win_of(boxes):
    """(M, 3, 3) window coordinates of triangles with these bounding boxes."""
    w = np.zeros((len(boxes), 3, 3))
    for i, (x0, y0, x1, y1) in enumerate(boxes):
        w[i, :, 0] = (x0, x1, x0)
        w[i, :, 1] = (y0, y0, y1)
        w[i, :, 2] = 0.5
    return w


def test_overlap_rule_at_its_boundary():
    region = (32, 8, 64, 24)
    boxes = [(28, 10, 31, 12),               # ends exactly one pixel before x0: sent
             (28, 10, 31 - STEP, 12),        # a step short of that: not sent
             (65, 10, 70, 12),               # starts one pixel past x1: sent
             (65 + STEP, 10, 70, 12),        # a step further: not sent
             (40, 2, 44, 7),                 # ends one pixel above y0: sent
             (40, 2, 44, 7 - STEP),          # not sent
             (40, 25, 44, 30),               # starts one pixel below y1: sent
             (40, 25 + STEP, 44, 30),        # not sent
             (31, 7, 32, 8),                 # the corner of the band: sent
             (0, 0, 100, 100)]               # around the region: sent
    got = overlaps(win_of(boxes), region)
    assert got.tolist() == [True, False, True, False, True, False, True, False, True, True]


#: (pixel box, tiles it is sent to: 0 top left, 1 top right, 2 bottom left, 3 bottom right)
TRIS = [((10, 5, 14, 9), {0}),
        ((26, 5, 30.5, 9), {0}),             # ends 1.5 px before x = 32: not in tile 1's band
        ((27, 5, 31.5, 9), {0, 1}),          # ends in the band [31, 32): tile 1 too
        ((32.5, 5, 36, 9), {0, 1}),          # starts in tile 0's band (32, 33]
        ((33.5, 5, 37, 9), {1}),             # starts past it
        ((10, 19, 14, 22.5), {0}),           # ends 1.5 px before y = 24
        ((10, 19, 14, 23.5), {0, 2}),        # ends in the band
        ((30, 22, 36, 28), {0, 1, 2, 3})]    # on the centre


def test_tiles_get_the_triangles_near_their_boundaries(tmp_path):
    obj = P.write_obj(tmp_path / "tris.obj", [P.pixel_tri(*b) for b, _ in TRIS])
    base = (*P.DISPLAY, *P.CAMERA, f"scene.mesh='{obj}'", "system.manna_nodes=2")
    one = P.run(tmp_path / "one", *base, trace=False)
    til = P.run(tmp_path / "tiles", *base, "system.decomposition=tiles", "system.channels=4", trace=False)
    assert one.stats["parameter_sets"] == len(TRIS)
    per = {t: sum(t in tiles for _, tiles in TRIS) for t in range(4)}
    assert per == {0: 7, 1: 4, 2: 2, 3: 1}
    ch = til.stats["per_frame"][0]["channels"]
    assert {t: ch[f"mono.{t}"]["parameter_sets"] for t in range(4)} == per
    arch = til.stats["architecture"]
    assert arch["polygons"] == len(TRIS)
    assert til.stats["parameter_sets"] == 14
    assert arch["overlap"] == pytest.approx(14 / 8, rel=1e-12)
    a, b = one.pixels()["frame0000-mono.png"], til.pixels()["frame0000-mono.png"]
    assert np.array_equal(a, b)
    # the centre triangle's pixels in all four tiles, beside both boundaries
    bg = a[0, 63]
    for y, x in ((22, 31), (22, 32), (24, 30), (24, 32)):
        assert not (a[y, x] == bg).all(), (x, y)
