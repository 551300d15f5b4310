"""Failure regime: frame-counter wraparound in the Z-filter (sec. 5).

The frame counter FC has only fcm_bits bits; it wraps every 2^bits
frames.  The design keeps "at the start of every frame FC differs from
every FCM entry" by re-initialising one of 2^bits - 1 FCM segments per
frame, so a stale z is never compared.  Driven past many wraps with a
moving scene, every frame must equal the frame a freshly cleared
renderer (a conventional z-buffer) draws, for every shading method (each
a branch of the one span loop, visa.fast.kernel).
"""
from __future__ import annotations

import numpy as np
import pytest

from manna.channels import channels
from manna.mesh import make_builtin_fixed
from manna.pipeline import node_frame
from manna.reflectance import Lighting, reflectance_maps
from manna.scene import model_at
from mannavisa.config import load_config
from visa.renderer import FastVisa


def frames_vs_fresh(cfg, mesh, frames):
    ch = channels(cfg)[0]
    lt = Lighting(cfg, ch.view)
    maps = reflectance_maps(lt, int(cfg["visa"]["rm_size"]))
    long_lived = FastVisa(cfg, lt)
    long_lived.load_rm(0, maps)
    bad = []
    for f in range(frames):
        # the invariant the design rests on, at the start of every frame
        assert np.all(long_lived.zf.fcm != long_lived.zf.fc), f
        out = node_frame(mesh, cfg, lt, model_at(cfg, f), ch.view, ch.proj)
        long_lived.begin_frame()
        long_lived.render(out.packed, out.side)
        long_lived.end_frame()
        fresh = FastVisa(cfg, lt)
        fresh.load_rm(0, maps)
        fresh.begin_frame()
        fresh.render(out.packed, out.side)
        fresh.end_frame()
        if not np.array_equal(long_lived.image(), fresh.image()):
            bad.append(f)
    return bad


@pytest.fixture(scope="module")
def torus():
    return make_builtin_fixed("spheres", 6)     # asymmetric about the spin axis


@pytest.mark.parametrize("bits", [1, 2, 3])
@pytest.mark.parametrize("method", ["reflectance-map", "fast-phong", "polar-angle", "gouraud", "phong"])
def test_wraparound_small_counters(torus, bits, method):
    # spin + a tilted view: z of every pixel changes from frame to frame,
    # coverage too, so a stale z would hide pixels
    cfg = load_config(None, ["display.width=64", "display.height=48", f"visa.fcm_bits={bits}",
                             f"visa.shading={method}", "scene.spin_deg_per_frame=23",
                             "camera.eye=[0.0, 1.5, 2.2]"])
    frames = 3 * (1 << bits) + 2
    assert frames_vs_fresh(cfg, torus, frames) == []


def test_wraparound_8bit_counter(torus):
    """The paper's 8-bit FCM: 255 segments, FC wraps after 256 frames."""
    cfg = load_config(None, ["display.width=40", "display.height=32", "visa.fcm_bits=8",
                             "visa.shading=fast-phong", "scene.spin_deg_per_frame=7"])
    assert frames_vs_fresh(cfg, torus, 270) == []
