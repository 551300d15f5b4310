"""study validate (mannavisa/studies/validate.py): the priors' sampling,
the rejection step of the held-out prediction, the summary error, the
Wilson interval, a small study end to end, bad input, and the generated
table of docs/validation.md."""
from __future__ import annotations

import json
import math

import numpy as np
import pytest

import runutil as U
from mannavisa import docgen
from mannavisa.cli import main
from mannavisa.studies import bands as B
from mannavisa.studies import validate as V
from mannavisa.studies.assumptions import ASSUMPTIONS, t_pixel_for


# --- priors -----------------------------------------------------------------------

def _draw(c, n=4000):
    return [c.sample(u) for u in (np.arange(n) + 0.5) / n]


def test_triangular_prior_peaks_at_its_mode():
    c = B.Constant("a.x", 20.0, 20.0, 120.0, False, "triangular", 20.0)
    v = np.array(_draw(c))
    assert v.min() >= 20 and v.max() <= 120
    # triangular with the peak at lo: the median is lo + (hi - lo)(1 - 1/sqrt 2)
    assert np.median(v) == pytest.approx(20 + 100 * (1 - 2 ** -0.5), rel=1e-3)


def test_log_triangular_is_symmetric_in_ratio():
    c = B.Constant("a.x", 64.0, 32.0, 128.0, False, "log-triangular", 64.0)
    v = np.array(_draw(c))
    assert np.median(v) == pytest.approx(64.0, rel=1e-3)
    assert np.mean(v < 45.25) == pytest.approx(np.mean(v > 90.51), abs=0.01)


def test_integer_prior_weighs_each_value_by_its_mass():
    """uniform over 4..15: each integer 1/12; triangular 1..8 peaking at 2:
    the mass of [k - 0.5, k + 0.5] under the triangle on [0.5, 8.5]."""
    c = B.Constant("a.n", 8, 4, 15, True, "uniform")
    v = np.array(_draw(c, 12000))
    for k in range(4, 16):
        assert np.mean(v == k) == pytest.approx(1 / 12, abs=1e-3)
    t = B.Constant("a.f", 2, 1, 8, True, "triangular", 2)
    v = np.array(_draw(t, 20000))
    a, m, b = 0.5, 2.0, 8.5

    def cdf(x):
        return (x - a) ** 2 / ((b - a) * (m - a)) if x <= m else 1 - (b - x) ** 2 / ((b - a) * (b - m))
    for k in range(1, 9):
        assert np.mean(v == k) == pytest.approx(cdf(k + 0.5) - cdf(k - 0.5), abs=2e-3)


def test_levels_prior_follows_its_weights():
    d = ASSUMPTIONS["study.fcm_display"]
    c = next(c for c in B.assumed() if c.key == d.key)
    v = np.array(_draw(c, 5000))
    assert np.mean(v == 1280 * 1024) == pytest.approx(0.4, abs=1e-3)
    assert set(v) == {lv for lv, _ in d.prov.levels}


def test_display_behind_t_pixel():
    """1280x1024 gives the default 20 ns; a smaller display, a slower clock."""
    assert t_pixel_for(1280 * 1024) == 20e-9
    assert t_pixel_for(1024 * 768) > 20e-9 > t_pixel_for(1600 * 1200)


def test_wilson_interval():
    lo, hi = B.wilson(7, 32)
    assert lo == pytest.approx(0.1102, abs=1e-4) and hi == pytest.approx(0.3875, abs=1e-4)   # by hand
    assert B.wilson(0, 10)[0] == pytest.approx(0.0, abs=1e-12) and B.wilson(10, 10)[1] == pytest.approx(1.0)
    assert B.wilson(0, 0) == (None, None)


def test_quantile_band():
    assert B.quantile_band(list(range(101))) == (5.0, 95.0)
    assert B.quantile_band([math.nan, None]) == (None, None)


# --- the held-out step --------------------------------------------------------------

def _sample(**over):
    s = {"polygons_per_s": 520e3, "visa_max": 2.4e6, "visa_pixels": 40e6, "fb_pixels_per_s": 40e6,
         "fcm_init_ms": 0.1, "rm_update_frames": 0.5}
    s.update(over)
    return s


def test_held_out_keeps_the_samples_the_other_figures_accept():
    """Held out the VISA rate: only samples whose other figures are within
    the tolerance count, whatever their VISA rate; the bound and the VISA
    rate read one measurement, so neither calibrates the other."""
    samples = ([_sample(visa_max=1.0e6) for _ in range(3)]                     # kept
               + [_sample(visa_max=3.0e6, fcm_init_ms=0.2) for _ in range(5)]   # FCM off by 2x
               + [_sample(visa_max=1.9e6, rm_update_frames=2.0)])               # not in real time
    rows = {r["figure"]: r for r in V.held_out(samples, 0.1)}
    r = rows["visa_max"]
    assert r["kept"] == 3 and r["prediction"] == 1.0e6
    assert r["log_ratio"] == pytest.approx(math.log(1.0 / 2.4)) and r["error"] == pytest.approx(-r["log_ratio"])
    assert "visa_more_than_2m" not in r["calibrated_on"] and "fcm_init_ms" in r["calibrated_on"]
    b = rows["visa_more_than_2m"]
    assert b["kept"] == 3 and b["holds_share"] == 0.0 and b["error"] == pytest.approx(math.log(2.0))
    # a figure no constant moves is not held out
    assert "polygons_per_s" not in rows
    # held out the FCM figure: the 5 samples at 0.2 ms fail the VISA rate's tolerance (3 M vs 2.4 M)
    f = rows["fcm_init_ms"]
    assert f["kept"] == 0 and f["prediction"] is None and f["error"] is None
    assert V.summary_error(list(rows.values())) == pytest.approx(np.median(
        [r["error"] for r in rows.values() if r["kind"] == "point" and r["error"] is not None]))


def test_bounds():
    assert V._ok("lower", 1.9e6, 2e6, 0.1) and not V._ok("lower", 1.7e6, 2e6, 0.1)
    assert V._ok("upper", 1.05, 1.0, 0.1) and not V._ok("upper", 1.2, 1.0, 0.1)
    assert not V._ok("point", math.nan, 1.0, 0.5)


# --- end to end and bad input -------------------------------------------------------

def test_small_study_end_to_end(capsys):
    """Three joint samples in this process: every figure measured, the
    table printed, the JSON complete; deterministic for its seed."""
    assert main(["study", "validate", "--samples", "3", "--jobs", "1", "--tolerance", "0.5", "--json"]) == 0
    s = json.loads(capsys.readouterr().out)
    assert s["samples"] == 3 and s["failed"] == 0 and s["tolerance"] == 0.5
    figs = {r["figure"] for r in s["held_out"]}
    assert {"visa_max", "visa_pixels", "fb_pixels_per_s", "fcm_init_ms", "rm_update_frames"} <= figs
    keys = {c["key"] for c in s["constants"]}
    assert {"study.polygon_aspect", "study.paper_nodes", "study.fcm_display", "visa.t_pixel"} <= keys
    for r in s["held_out"]:
        assert 0 <= r["kept"] <= 3 and r["samples"] == 3
    again = V.validate_study(samples=3, tolerance=0.5, jobs=1)
    assert [r["prediction"] for r in again["held_out"]] == [r["prediction"] for r in s["held_out"]]
    assert "summary error" in V.format_text(again)


@pytest.mark.parametrize("args, words", [
    (["--tolerance", "0"], ["--tolerance", "> 0"]),
    (["--tolerance", "-0.1"], ["--tolerance"]),
    (["--samples", "0"], ["--samples", "at least 1"]),
    (["--prior", "visa.no_such=uniform"], ["visa.no_such", "unknown constant"]),
    (["--prior", "visa.bank_fifo=gauss"], ["visa.bank_fifo", "gauss"]),
    (["--prior", "visa.t_scanline=log-uniform"], ["visa.t_scanline", "lo > 0"]),
])
def test_bad_input_is_one_line_and_exit_2(capsys, args, words):
    assert main(["study", "validate", *args]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and err.startswith("mannavisa: error:"), err
    for w in words:
        assert w in err, err


def test_prior_override_changes_the_draws():
    c = next(c for c in V.constants(["visa.bank_fifo=uniform"]) if c.key == "visa.bank_fifo")
    assert c.prior == "uniform"
    d = next(c for c in V.constants() if c.key == "visa.bank_fifo")
    assert d.prior == "triangular"
    # the display carries no t_pixel here: t_pixel is released with its own prior
    disp = next(c for c in V.constants() if c.key == "study.fcm_display")
    assert disp.set_texts(1024 * 768) == []


# --- docs/validation.md -------------------------------------------------------------

def test_validation_doc_table_is_the_tools():
    """docs/validation.md's held-out table is `study validate --write-docs`'s
    rendering of the result kept beside it (docgen re-renders and compares)."""
    text = (U.ROOT / "docs" / "validation.md").read_text()
    assert docgen.expected(docgen.VALIDATION_DOC, text) == text
    m = docgen._DATA.search(text)
    data = json.loads(m.group(1))
    assert data["samples"] >= 1024 and len(data["held_out"]) >= 4
    for r in data["held_out"]:
        assert r["label"] in text


def test_shifts_report_what_the_calibration_taught():
    samples = [{"a.x": float(i), "a.y": 5.0} for i in range(1, 11)]
    keep = np.array([i >= 6 for i in range(1, 11)])
    sh = V.shifts(samples, keep, ["a.y", "a.x"])
    assert sh[0]["key"] == "a.x" and sh[0]["prior_median"] == 5.5 and sh[0]["kept_median"] == 8.0
    assert sh[0]["shift"] == pytest.approx(0.25)          # 8 sits at the 75 % of 1..10
    assert sh[1] == {"key": "a.y", "prior_median": 5.0, "kept_median": 5.0, "shift": 0.0}
