"""Failure regime: close perspective (paper sec. 4, Figure 7).

The reflectance map assumes a parallel view (V = +z for every pixel).
When the projection centre comes close to the object the true view
vector varies across it and the RM's highlight lands in the wrong place.
The visual angle is the angle a unit sphere subtends at the eye
(distance 1 / sin(angle / 2), fov chosen so the sphere fills the frame
alike): the RM's error against local-viewer phong must grow with it.
"""
from __future__ import annotations

import math

import pytest

from mannavisa.studies import accuracy as A
from mannavisa.config import load_config

ANGLES = (11.0, 30.0, 50.0)


@pytest.fixture(scope="module")
def cfg():
    return load_config(None)


@pytest.fixture(scope="module")
def rm(cfg):
    return A.visual_angle_errors(cfg, ANGLES, size=160)


def test_camera_subtends_the_angle():
    for a in ANGLES:
        cam = A.visual_angle_camera(a)
        d = cam["eye"][2]
        assert 2 * math.degrees(math.asin(1 / d)) == pytest.approx(a)
        # the sphere's image radius is the same fraction of the frame
        assert math.tan(math.radians(a / 2)) / math.tan(math.radians(cam["fov_y"] / 2)) == pytest.approx(A.FIGURE7_FILL)
        assert 0 < cam["near"] < d - 1 and cam["far"] > d + 1


def test_rm_error_grows_with_visual_angle(rm):
    """The correctness claim is structural: the RM's error and its highlight
    displacement grow strictly with the visual angle (the parallel-view
    assumption fails more the closer the eye).  The pixel and dB figures
    are regression floors taken from the code's own output (measured
    1.4 / 8.9 px and 40.2 dB, docs/accuracy.md), not derived bounds."""
    psnr = [r["psnr_db"] for r in rm]
    disp = [r["displacement_px"] for r in rm]
    assert psnr[0] > psnr[1] > psnr[2], psnr
    assert disp[0] < disp[1] < disp[2], disp
    # regression floors (the code's own output, docs/accuracy.md, 160 px
    # frames): at 11 degrees the RM is within a few pixels of exact phong, at
    # 50 degrees it is not
    assert disp[0] < 3.0 and disp[2] > 5.0
    assert psnr[0] > 35.0


def test_rm_matches_parallel_view_phong_at_any_angle(cfg):
    """Against phong with the viewer at infinity (the RM's own geometry)
    the error does not depend on the visual angle."""
    out = []
    for a in ANGLES:
        c = A.visual_angle_cfg(cfg, a, 160)
        c = A.with_settings(c, visa__local_viewer=False)
        out.append(A.method_error(c, "reflectance-map")["psnr"])
    assert min(out) > 35.0 and max(out) - min(out) < 6.0, out


@pytest.mark.parametrize("method", ["fast-phong", "polar-angle"])
def test_per_triangle_view_vector_keeps_the_highlight(cfg, rm, method):
    """Fast Phong and polar angle take V per triangle (local viewer): at
    50 degrees their highlight stays far closer to exact phong than the RM's."""
    r = A.visual_angle_errors(cfg, (50.0,), size=160, method=method)[0]
    assert r["displacement_px"] < 0.3 * rm[-1]["displacement_px"]
    assert r["psnr_db"] > rm[-1]["psnr_db"] + 10


def test_figure7_files(cfg, tmp_path):
    rows = A.figure7(cfg, tmp_path, size=96)
    assert (tmp_path / "figure7.png").stat().st_size > 1000
    text = (tmp_path / "figure7.csv").read_text().splitlines()
    assert text[0].startswith("angle_deg,") and len(text) == 4
    assert [r["angle_deg"] for r in rows] == list(ANGLES)
