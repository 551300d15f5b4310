"""Multi-object scenes at their boundaries (issue 27): the RM slot
planner asked for exactly half the slots and exactly all of them, the
screen-door mask's orientation on the rendered image (an expected
pattern written out here, not the shared `screened` function), and
camera paths whose keys have different `up` vectors, interpolated by
hand."""
from __future__ import annotations

import math

import numpy as np
import pytest

import pinutil as P
from manna.camerapath import camera_at
from manna.rmplan import Load, RMPlanner
from mannavisa.config import load_config
from visa import screendoor


# -- RM slot planner -------------------------------------------------------------------

def test_planner_at_exactly_half_the_slots():
    """Four slots (half of eight) still double-buffer; five do not; a
    frame after a five-slot frame does not either (the other bank may be
    overwritten)."""
    p = RMPlanner()
    a, b, c, d = ("a", 1), ("b", 3), ("c", 1), ("d", 1)
    # frame 0: 1 + 3 = 4 slots: double-buffered, bank 0, loaded at start-up
    f0 = p.plan(0, [(0, *a), (1, *b)])
    assert f0.double and f0.n_phases == 1
    assert f0.slot == {0: 0, 1: 1}
    assert f0.early == [Load(0, "a", 0, 1, 0), Load(1, "b", 1, 3, 0)] and f0.inframe == []
    # frame 1: the same maps are in the bank in use: nothing to load
    f1 = p.plan(1, [(0, *a), (1, *b)])
    assert f1.double and f1.slot == {0: 0, 1: 1} and f1.early == [] and f1.inframe == []
    # frame 2: new maps, 4 slots: loaded into the other bank (4..7) during frame 1
    f2 = p.plan(2, [(0, *c), (1, *b)])
    assert f2.double and f2.slot == {0: 4, 1: 5}
    assert f2.early == [Load(0, "c", 4, 1, 0), Load(1, "b", 5, 3, 0)] and f2.inframe == []
    # frame 3: 5 slots: phased from slot 0; b is still in slots 1..3 from frame 0
    f3 = p.plan(3, [(0, *c), (1, *b), (2, *d)])
    assert not f3.double and f3.n_phases == 1
    assert f3.slot == {0: 0, 1: 1, 2: 4}
    assert f3.early == [] and f3.inframe == [Load(0, "c", 0, 1, 0), Load(2, "d", 4, 1, 0)]
    # frame 4: 4 slots again, but frame 3 used 5: phased (no free bank to fill during frame 3)
    f4 = p.plan(4, [(0, *a), (1, *b)])
    assert not f4.double and f4.slot == {0: 0, 1: 1}
    assert f4.inframe == [Load(0, "a", 0, 1, 0)]
    # frame 5: 4 slots after 4: double-buffered again; bank 0 holds frame 4's maps
    f5 = p.plan(5, [(0, *a), (1, *b)])
    assert f5.double and f5.slot == {0: 0, 1: 1} and f5.early == [] and f5.inframe == []
    # frame 6: a new map: into bank 1, where b is still in 5..7 from frame 2 (d was in 4)
    f6 = p.plan(6, [(0, *c), (1, *b)])
    assert f6.double and f6.slot == {0: 4, 1: 5}
    assert f6.early == [Load(0, "c", 4, 1, 0)] and f6.inframe == []


def test_planner_at_exactly_all_the_slots():
    """Eight slots are one phase; a ninth opens a second phase from slot 0."""
    sets = [(0, "a", 3), (1, "b", 3), (2, "c", 1), (3, "d", 1)]
    f = RMPlanner().plan(0, sets)
    assert not f.double and f.n_phases == 1
    assert f.slot == {0: 0, 1: 3, 2: 6, 3: 7} and f.maps == 8
    f = RMPlanner().plan(0, sets + [(4, "e", 1)])
    assert f.n_phases == 2
    assert f.slot == {0: 0, 1: 3, 2: 6, 3: 7, 4: 0} and f.phase == {0: 0, 1: 0, 2: 0, 3: 0, 4: 1}
    # start-up loads the first phase; the second is a reload inside the frame
    assert [l.set_id for l in f.early] == [0, 1, 2, 3] and f.inframe == [Load(4, "e", 0, 1, 1)]


def test_planner_every_frame_reloads_the_same_maps():
    p = RMPlanner(every_frame=True)
    p.plan(0, [(0, "a", 1)])
    f1 = p.plan(1, [(0, "a", 1)])
    assert f1.double and f1.slot == {0: 4} and f1.early == [Load(0, "a", 4, 1, 0)]


# -- screen door -----------------------------------------------------------------------

def test_door_levels_at_their_rounding_boundaries():
    """level = round(16 t / 255), written out: 16 x 7 / 255 = 0.44, 16 x 8 /
    255 = 0.50, 16 x 247 / 255 = 15.50 (just under), 16 x 248 / 255 = 15.56."""
    want = {0: 0, 7: 0, 8: 1, 23: 1, 24: 2, 127: 8, 128: 8, 247: 15, 248: 16, 255: 16}
    assert {t: int(screendoor.level(t)) for t in want} == want
    assert screendoor.coverage(0) == 1.0 and screendoor.coverage(255) == 0.0


#: the order in which a 4 x 4 cell's pixels (x mod 4, y mod 4; y down, as the
#: image rows) are removed as the level rises: Bayer's dither matrix read
#: by threshold, written out here independently of visa.screendoor.BAYER4
ORDER = [(0, 0), (2, 2), (2, 0), (0, 2), (1, 1), (3, 3), (3, 1), (1, 3),
         (1, 0), (3, 2), (3, 0), (1, 2), (0, 1), (2, 3), (2, 1), (0, 3)]


def expected_removed(level: int, w: int, h: int) -> np.ndarray:
    gone = set(ORDER[:level])
    return np.array([[(x % 4, y % 4) in gone for x in range(w)] for y in range(h)])


@pytest.mark.parametrize("level", [1, 3, 6])
def test_mask_function_in_its_orientation(level):
    got = np.array([[screendoor.screened(level, x, y) for x in range(8)] for y in range(8)])
    assert np.array_equal(got, expected_removed(level, 8, 8))


@pytest.mark.parametrize("arch", [(), ("system.decomposition=tiles", "system.channels=3")],
                         ids=["one-visa", "tiles-3"])
def test_rendered_mask_in_its_orientation(tmp_path, arch):
    """A screen-door object over the whole screen, transparency byte 48
    (level 3): exactly the pixels (0, 0), (2, 0), (2, 2) of every 4 x 4
    cell show the background; in three tiles too, whose regions start at
    x = 21 and 42 (the mask is the screen's, not the region's)."""
    quad = P.write_obj(tmp_path / "quad.obj", P.rect_tris(-16, -12, 80, 60, 0.0))
    t = 48 / 255
    o = P.run(tmp_path / "out", *P.DISPLAY, *P.CAMERA, f"scene.objects=[{{mesh='{quad}', transparency={t!r}}}]",
              *arch, config=None, trace=False)
    img = o.pixels()["frame0000-mono.png"]
    bg = np.zeros(3, np.uint8)
    removed = (img == bg).all(axis=2)
    assert np.array_equal(removed, expected_removed(3, P.W, P.H))
    ch = o.stats["totals"]
    assert ch["pixels_written"] == P.W * P.H * 13 // 16


# -- camera paths ----------------------------------------------------------------------

def cfg_with_keys(keys):
    txt = ", ".join(f"{{frame={f}, eye={list(e)}, target={list(t)}, up={list(u)}}}" for f, e, t, u in keys)
    return load_config(None, [f"camera.keys=[{txt}]"])


def close(a, b):
    assert np.allclose(np.asarray(a, float), np.asarray(b, float), rtol=0, atol=1e-12), (a, b)


def test_two_keys_with_different_up():
    """Two keys: the ends have zero velocity, so the eye moves by the
    Hermite basis 3 s^2 - 2 s^3; up is the straight line between the
    keys' up vectors, normalised."""
    cfg = cfg_with_keys([(0, (0, 0, 5), (0, 0, 0), (0, 1, 0)), (10, (10, 0, 5), (0, 0, 0), (1, 0, 0))])
    e, t, u = camera_at(cfg, 5)
    close(e, (5, 0, 5))
    close(t, (0, 0, 0))
    close(u, (1 / math.sqrt(2), 1 / math.sqrt(2), 0))
    e, t, u = camera_at(cfg, 2.5)         # s = 1/4: 3/16 - 2/64 = 0.15625
    close(e, (1.5625, 0, 5))
    close(u, np.array([1, 3, 0]) / math.sqrt(10))     # (1/4, 3/4, 0) normalised
    e, t, u = camera_at(cfg, 7.5)         # s = 3/4: 27/16 - 54/64 = 0.84375
    close(e, (8.4375, 0, 5))
    close(u, np.array([3, 1, 0]) / math.sqrt(10))


def test_three_keys_with_different_up():
    """Three unequally spaced keys: the inner key's velocity is the chord
    (10 - 0) / (10 - 0) = 1 per frame; up is piecewise linear between
    the keys (the last one not of unit length: the line, then normalised);
    before the first key and after the last the camera holds still."""
    cfg = cfg_with_keys([(0, (0, 0, 5), (0, 0, 0), (0, 1, 0)), (4, (4, 0, 5), (0, 1, 0), (1, 0, 0)),
                         (10, (10, 0, 5), (0, 0, 0), (0, 1, 1))])
    # frame 2: s = 1/2 of 4 frames: h00 = h01 = 1/2, h10 = 1/8, h11 = -1/8;
    # eye x = 4/2 + (-1/8) 4 x 1 = 1.5; target y = 1/2 + (-1/8) 4 x (0 - 0) / 10 = 0.5
    e, t, u = camera_at(cfg, 2)
    close(e, (1.5, 0, 5))
    close(t, (0, 0.5, 0))
    close(u, np.array([1, 1, 0]) / math.sqrt(2))
    # frame 7: s = 1/2 of 6 frames: eye x = 4/2 + (1/8) 6 x 1 + 10/2 = 7.75;
    # target y = 1/2 (key 1's 1) + (1/8) 6 x (0 - 0) / 10 = 0.5
    e, t, u = camera_at(cfg, 7)
    close(e, (7.75, 0, 5))
    close(t, (0, 0.5, 0))
    close(u, np.array([1, 1, 1]) / math.sqrt(3))     # (1/2, 1/2, 1/2)
    # frame 4 is the key itself; frame 1: s = 1/4 from (0, 1, 0) to (1, 0, 0)
    close(camera_at(cfg, 4)[2], (1, 0, 0))
    close(camera_at(cfg, 1)[2], np.array([1, 3, 0]) / math.sqrt(10))
    for f, key in ((-3, 0), (0, 0), (12, 2), (10, 2)):
        e, t, u = camera_at(cfg, f)
        want_e = ((0, 0, 5), (4, 0, 5), (10, 0, 5))[key]
        want_u = ((0, 1, 0), (1, 0, 0), (0, 1 / math.sqrt(2), 1 / math.sqrt(2)))[key]
        close(e, want_e)
        close(u, want_u)
