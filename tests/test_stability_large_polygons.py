"""Failure regime: large polygons.

Gouraud interpolates lightness, so a highlight inside a polygon (between
its vertices) is lost; fast Phong's Taylor series and the polar-angle
interpolation approximate the normal's variation, so their errors grow
with the angle between the vertex normals, i.e. with the polygon size on
a curved surface (docs/accuracy.md, "Envelope").  Every method stays a
valid image: no crash, no NaN, no garbage pixel.
"""
from __future__ import annotations

import numpy as np
import pytest

from mannavisa.studies import accuracy as A
from mannavisa.config import load_config

SIZES = (15, 60, 240, 960)      # mean on-screen polygon area, pixels


@pytest.fixture(scope="module")
def sweep():
    cfg = load_config(None, ["camera.fit=off"])      # the default camera at z = 3
    out = {}
    for pp in SIZES:
        c = A.polygon_size_cfg(cfg, pp, (320, 256))
        mesh = A.scene_mesh(c)
        ref = A.render_run(A.with_settings(c, visa__shading="phong"), 1, mesh)
        # angle between the vertex normals of a face (largest pair), mean over faces
        n = mesh.normals[mesh.faces]
        cos = np.minimum.reduce([np.sum(n[:, i] * n[:, (i + 1) % 3], axis=1) for i in range(3)])
        angle = float(np.degrees(np.arccos(np.clip(cos, -1, 1))).mean())
        for m in ("fast-phong", "polar-angle", "gouraud"):
            run = A.render_run(A.with_settings(c, visa__shading=m), 1, mesh)
            fr = run.frames[0]
            r = A.compare_runs(ref, run, flip=False)[0]
            out[pp, m] = dict(psnr=r["psnr"], peak=A.peak_lightness(ref.frames[0]) - A.peak_lightness(fr),
                              angle=angle, garbage=A.garbage_pixels(fr.image, fr.coverage, c, m),
                              stats=fr.stats, covdiff=r["coverage_diff"])
    return out


@pytest.mark.parametrize("method", ["fast-phong", "polar-angle"])
def test_error_grows_with_polygon_size(sweep, method):
    """The correctness claim is structural: the error grows strictly with
    the polygon size, because the angle between the vertex normals does.
    The dB figures at the end are regression floors taken below the code's
    own output (measured 60.7 / 45.3 dB for fast Phong, 60.0 / 40.1 dB for
    polar angle at 15 / 960 px, docs/accuracy.md), not derived bounds."""
    psnr = [sweep[pp, method]["psnr"] for pp in SIZES]
    assert all(a > b for a, b in zip(psnr, psnr[1:])), psnr
    # ... because the angle between the vertex normals grows
    ang = [sweep[pp, method]["angle"] for pp in SIZES]
    assert all(a < b for a, b in zip(ang, ang[1:])), ang
    # regression floors (the code's own output, docs/accuracy.md): > 55 dB at
    # 15 px, > 38 dB at 960 px
    assert psnr[0] > 55 and psnr[-1] > 38


def test_fast_phong_beats_polar_on_large_polygons(sweep):
    """Second-order terms follow the normal's turn better than linear
    angles once the polygons span tens of degrees."""
    assert sweep[960, "fast-phong"]["psnr"] > sweep[960, "polar-angle"]["psnr"]


def test_gouraud_loses_interior_highlights(sweep):
    deficit = [sweep[pp, "gouraud"]["peak"] for pp in SIZES]
    assert deficit[0] <= 1 / 255 + 1e-9           # small polygons: the peak is kept
    assert deficit[-1] > 0.1                      # large ones: > 10 % of the range lost
    assert all(a <= b + 1 / 255 for a, b in zip(deficit, deficit[1:]))
    for pp in SIZES:
        assert sweep[pp, "gouraud"]["psnr"] < sweep[pp, "fast-phong"]["psnr"]


def test_never_garbage(sweep):
    for (pp, m), r in sweep.items():
        assert r["garbage"] == 0, (pp, m)
        assert r["covdiff"] == 0, (pp, m)
        assert np.isfinite(r["psnr"])


def test_setup_guards_are_counted(sweep):
    """Slivers at the silhouette overflow the coefficient / angle planes;
    setup counts them and falls back (docs: fast_phong_fallback, polar_flat)."""
    st = sweep[60, "fast-phong"]["stats"]
    assert st["fast_phong_fallback"] >= st["fast_phong_saturated"] >= 1
    # polar angles are set up like Gouraud values: setup shades a sliver
    # whose planes would overflow flat (gouraud_flat); what still saturates
    # is flattened by the polar guard (polar_flat)
    pst = sweep[60, "polar-angle"]["stats"]
    assert pst.get("gouraud_flat", 0) + pst["polar_flat"] >= 1
