"""The XYZ pipeline's timing (sec. 3.2): the scanline initializer computes
each scanline in Algorithm 1's four steps and hands its span to the PCC
through a FIFO; the Z-filter's z-memory path (sec. 5); the RGB pipeline's
drain; timing-only rendering.  The fast path and the scalar reference
agree to the picosecond, and the FIFO's effect comes out of the model."""
from __future__ import annotations

import numpy as np
import pytest

from conftest import Scene, small_cfg
from mannavisa.studies import paper as PT
from mannavisa.system.driver import FrameDriver
from pinutil import rect_pset
from test_reference import run_both
from visa import paramset as ps
from visa.reference import ReferenceVisa
from visa.renderer import FastVisa

NS = 1000   # ps




def cat(*fs):
    return {k: np.concatenate([f[k] for f in fs]) for k in ps.FIELDS}


# an image bus and banks too fast to stall: the SI, the FIFO and the PCC alone
NO_STALL = ["visa.t_fb_write=1e-12", "visa.bank_fifo=8", "visa.t_zcompare=0"]


@pytest.mark.parametrize("cls", [FastVisa, ReferenceVisa])
@pytest.mark.parametrize("depth, expect_ns", [(128, 11_620), (1, 15_320)])
def test_fifo_lets_the_si_run_ahead_exactly(cls, depth, expect_ns):
    """A 64 x 8 rectangle (long spans: the PCC is the slower unit) then a
    one-pixel column of 64 rows (the SI is).  With a deep FIFO the SI
    computes the column's spans while the PCC still draws the rectangle:
    100 ns until the first span, 8 x 64 + 64 pixels of 20 ns = 11,620 ns.
    With one entry the SI gets one span ahead only and the column runs at
    the SI's 80 ns per scanline: 15,320 ns."""
    cfg = small_cfg(*NO_STALL, f"visa.si_fifo_depth={depth}", width=80, height=80)
    r = cls(cfg)
    r.begin_frame()
    dt = r.render(None, fields=cat(rect_pset(0, 0, 64, 8), rect_pset(70, 8, 71, 72)))
    assert dt == expect_ns * NS
    st = r.end_frame()
    assert st["pixels_written"] == 64 * 8 + 64 and st["scanlines"] == 72


def test_si_free_is_the_pixel_clock():
    """si_clocks_per_scanline = 0 (the SI costs nothing): one pixel per
    clock and the triangles' register swaps hidden behind the PCC."""
    cfg = small_cfg(*NO_STALL, "visa.si_clocks_per_scanline=0", width=80, height=80)
    r = FastVisa(cfg)
    r.begin_frame()
    assert r.render(None, fields=cat(rect_pset(0, 0, 64, 8), rect_pset(70, 8, 71, 72))) == (20 + 576 * 20) * NS


@pytest.mark.parametrize("sets", [
    ["visa.si_fifo_depth=1", "visa.si_clocks_per_scanline=7", "visa.t_scanline=10e-9"],
    ["visa.si_fifo_depth=3", "visa.t_triangle=100e-9", "visa.bank_fifo=1", "visa.t_zcompare=35e-9"],
    ["visa.si_clocks_per_scanline=0", "visa.rgb_stages=0", "visa.t_zcompare=0"],
])
def test_fast_path_equals_reference_with_the_xyz_timing(sets):
    """Bit for bit (both halves, z, FCM, every counter, the clock) on a torus
    with overdraw (z comparisons), for SI, FIFO and Z-filter settings far
    from the defaults, over frames."""
    cfg = small_cfg("camera.eye=[0.5, 1.2, 2.0]", "scene.spin_deg_per_frame=15", *sets)
    _, _, _, last = run_both(cfg, Scene(cfg, "torus", 10), frames=2)
    assert last["z_comparisons"] > 0


def test_z_comparisons_cost_the_z_memory_cycle():
    """A pixel with FCM == FC pays t_zcompare; the convex sphere's pixels
    never do (its rows of study paper do not depend on it)."""
    times = {}
    for tz in (0, 20e-9):
        cfg = small_cfg("camera.eye=[0.5, 1.2, 2.0]", f"visa.t_zcompare={tz}", *NO_STALL[:2])
        r = FastVisa(cfg, Scene(cfg, "torus", 10).lighting)
        r.begin_frame()
        times[tz] = r.render(Scene(cfg, "torus", 10).frame(0).packed)
        st = r.end_frame()
    assert st["z_comparisons"] > 0
    assert times[20e-9] > times[0]
    cfg = small_cfg()
    st, *_ = PT.render_once(cfg)
    assert st["z_comparisons"] == 0


def test_rgb_pipeline_drains_once_per_frame():
    """20 stages x 20 ns at each frame's end, before the FCM init."""
    ends = {}
    for stages in (0, 20):
        cfg = small_cfg(f"visa.rgb_stages={stages}")
        r = FastVisa(cfg)
        for _ in range(2):
            r.begin_frame()
            r.render(None, fields=rect_pset(2, 2, 30, 20))
            st = r.end_frame()
        ends[stages] = r.t
    assert ends[20] - ends[0] == 2 * 20 * 20 * NS
    assert st["pipeline_drain_s"] == pytest.approx(400e-9)


def test_the_fifo_effect_on_15_pixel_polygons():
    """The issue's mechanism check on the 15-pixel workload (the default
    sphere, 320x256): a slow SI with a one-entry FIFO lowers the polygon
    rate against a free SI, and a deeper FIFO wins part of it back."""
    packed = FrameDriver(small_cfg(width=320, height=256), channels=1, shade=False).frame(0)[0].out.packed

    def rate(*extra):
        return PT.visa_rates(PT.render_packed(small_cfg(*extra, width=320, height=256), packed))["polygons_per_s"]
    free = rate("visa.si_clocks_per_scanline=0")
    one = rate("visa.si_clocks_per_scanline=4", "visa.si_fifo_depth=1")
    deep = rate("visa.si_clocks_per_scanline=4", "visa.si_fifo_depth=256")
    assert free > deep > one
    assert (deep - one) / (free - one) > 0.1, (free, deep, one)
    # the effect is the SI's: with an SI that costs nothing (no scanline
    # clocks, no register swap) the FIFO's depth changes nothing; the swap
    # alone is what a one-entry FIFO cannot hide behind the PCC
    idle = ["visa.si_clocks_per_scanline=0", "visa.t_triangle=0"]
    assert rate(*idle, "visa.si_fifo_depth=1") == rate(*idle, "visa.si_fifo_depth=256") > free
    assert rate("visa.si_clocks_per_scanline=0", "visa.si_fifo_depth=1") < free


@pytest.mark.parametrize("shading", ["reflectance-map", "gouraud", "fast-phong"])
def test_timing_only_gives_the_same_times_and_counts(shading):
    """shade=False: the same counters and virtual time, no colour written."""
    cfg = small_cfg(f"visa.shading={shading}", "camera.eye=[0.5, 1.2, 2.0]", "scene.mesh=torus")
    out = []
    for shade in (True, False):
        drv = FrameDriver(cfg, shade=shade)
        cf, = drv.frame(0)
        out.append((cf.stats, drv.visas[cf.name].t, cf.image))
    (a, ta, ia), (b, tb, ib) = out
    keys = ("parameter_sets", "scanlines", "pixels_generated", "pixels_written", "pixels_hidden",
            "z_comparisons", "z_comparisons_skipped", "fb_stall_s", "fcm_init_s", "pipeline_drain_s")
    assert {k: a[k] for k in keys} == {k: b[k] for k in keys}
    assert ta == tb and a["pixels_written"] > 0
    assert ia.any() and not ib.any()


def test_distributed_run_restarts_the_si_each_frame():
    """A distributed VISA keeps each frame's times from 0: two frames of
    the same scene take the same virtual time, with the SI modeled."""
    from mannavisa.system.run import run
    from network.host.transport import InprocTransport
    cfg = small_cfg("visa.si_fifo_depth=2", width=160, height=128)
    stats, _ = run(cfg, InprocTransport(), 2)
    a, b = (fr["channels"]["mono"] for fr in stats["per_frame"])
    assert a["end_s"] == b["end_s"] and a["busy_s"] == b["busy_s"] > 0
