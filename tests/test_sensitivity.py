"""`mannavisa study sensitivity`: the assumed constants' ranges as points
(one at a time, seeded joint samples, corners), the bands, results.csv,
the tornado charts, summary.json with claim_share; bad input."""
from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np
import pytest

from conftest import small_cfg
from mannavisa.cli import main
from mannavisa.config import model_constants
from mannavisa.errors import UserError
from mannavisa.studies import bands as B
from mannavisa.studies.assumptions import rows as assumption_rows
from mannavisa.studies import sensitivity as S
from mannavisa.system.driver import FrameDriver

MONO = str(Path(__file__).resolve().parents[1] / "configs" / "mono.toml")
SMALL = ["display.width=160", "display.height=128", "scene.polygon_pixels=6"]
PNG = b"\x89PNG\r\n\x1a\n"


def test_assumed_constants_are_the_registrys():
    cs = B.assumed()
    reg = [r for r in model_constants() if r["provenance"] == "assumed" and r["config_key"] and r["timing"]]
    # then the study's own assumptions (studies.assumptions), each with its --set texts
    reg += [r for r in assumption_rows()]
    assert [c.key for c in cs] == [r["key"] for r in reg]
    assert "visa.atan_bits" not in {c.key for c in cs}          # pixels only
    for c in cs:
        assert c.lo <= c.value <= c.hi


def test_joint_samples_deterministic_and_in_range():
    cs = B.assumed()
    a, b = B.joint_points(cs, 20, 7), B.joint_points(cs, 20, 7)
    assert a == b and a != B.joint_points(cs, 20, 8)
    for _, _, p in a:
        for c in cs:
            v = p[c.key]
            assert c.lo <= v <= c.hi and isinstance(v, int) == c.integer
    # log-uniform over a wide range: the median sits near the geometric mean
    fifo = next(c for c in cs if c.key == "visa.si_fifo_depth")
    vals = [p[fifo.key] for _, _, p in B.joint_points(cs, 400, 1)]
    assert fifo.log and 12 <= np.median(vals) <= 40


def test_oat_and_corners():
    cs = [B.Constant("a.x", 2.0, 1.0, 4.0, False), B.Constant("a.y", 3, 3, 9, True)]
    pts = B.oat_points(cs)
    assert [p[1] for p in pts] == ["a.x=lo", "a.x=hi", "a.y=hi"]       # y's lo is its default
    rows = [{"kind": "baseline", "label": "defaults", "f": 10.0},
            {"kind": "oat", "label": "a.x=lo", "f": 12.0}, {"kind": "oat", "label": "a.x=hi", "f": 7.0},
            {"kind": "oat", "label": "a.y=hi", "f": 11.0}]
    hi, lo = B.corner_points(cs, rows, "f")
    assert hi[2] == {"a.x": 1.0, "a.y": 9} and lo[2] == {"a.x": 4.0}
    t = B.tornado(rows, cs, "f")
    assert [d["key"] for d in t] == ["a.x", "a.y"] and t[0]["swing"] == 5.0 and t[1]["figure_lo"] == 10.0
    assert B.band(rows, "f") == (7.0, 12.0)


def test_no_swept_constant_changes_what_manna_computes():
    """The study reuses a worker's parameter sets across points: every
    assumed constant at either end leaves them as they are, but the test
    scene's shape (study.polygon_aspect), whose --set texts are the scene
    ones the worker keys its scenes by (sensitivity.scene_sets)."""
    base = FrameDriver(small_cfg(), channels=1).frame(0)[0].out.packed
    for c in B.assumed():
        for v in (c.lo, c.hi):
            sets = c.set_texts(v)
            packed = FrameDriver(small_cfg(*sets), channels=1, shade=False).frame(0)[0].out.packed
            if S.scene_sets(sets):
                assert c.key == "study.polygon_aspect" and not np.array_equal(packed, base)
            else:
                assert np.array_equal(packed, base), c.key


@pytest.mark.parametrize("args, words", [
    (["--samples", "-3"], ["--samples", "-3"]),
    (["--constant", "visa.no_such"], ["visa.no_such", "unknown constant"]),
    (["--constant", "visa.t_pixel"], ["visa.t_pixel", "derived"]),
    (["--range", "visa.bank_fifo=8..2"], ["visa.bank_fifo", "lo 8 > hi 2"]),
    (["--range", "visa.bank_fifo=0..2"], ["visa.bank_fifo", "between 1 and"]),
    (["--range", "visa.si_fifo_depth=2..x"], ["visa.si_fifo_depth", "numbers"]),
    (["--range", "system.nope=1..2"], ["system.nope", "unknown constant"]),
])
def test_bad_input_is_one_line_and_exit_2(tmp_path, capsys, args, words):
    out = tmp_path / "s"
    assert main(["study", "sensitivity", MONO, "--out", str(out), *args]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and err.startswith("mannavisa: error:")
    for w in words:
        assert w in err, err
    assert not out.exists()
    with pytest.raises(UserError):
        B.joint_points(B.assumed(), -1, 0)


def _csv(path):
    with open(path, newline="") as f:
        rd = csv.DictReader(f)
        return rd.fieldnames, list(rd)


def test_study_outputs(tmp_path, capsys):
    """A small study through the CLI and the process pool: one row per
    point, the constants and the figures in results.csv, a tornado per
    figure, summary.json's bands and claim_share from the joint rows."""
    out = tmp_path / "sens"
    only = ["visa.si_clocks_per_scanline", "visa.si_fifo_depth", "manna.cycles_setup"]
    argv = ["study", "sensitivity", MONO, "--out", str(out), "--samples", "2", "--seed", "5", "--jobs", "2"]
    for k in only:
        argv += ["--constant", k]
    for s in SMALL:
        argv += ["--set", s]
    assert main(argv + ["--range", "visa.si_fifo_depth=2..64"]) == 0
    text = capsys.readouterr().out
    assert "claim_share" in text and "VISA alone" in text
    cols, rows = _csv(out / "results.csv")
    assert cols[:2] == ["kind", "label"] and cols[2:5] == only and cols[-1] == "error"
    assert set(cols) - set(only) <= set(S.RESULT_DOC)          # docs/outputs.md lists them
    assert all(json.loads(r["config"])["visa"]["si_fifo_depth"] == int(r["visa.si_fifo_depth"]) for r in rows)
    kinds = [r["kind"] for r in rows]
    # baseline, 1 + 2 + 2 one-at-a-time ends (si_clocks' hi is its default), 2 joint, corners
    assert kinds[:8] == ["baseline"] + ["oat"] * 5 + ["joint"] * 2
    assert set(kinds[8:]) <= {"corner"} and len(kinds) > 8
    assert not any(r["error"] for r in rows)
    assert {r["visa.si_fifo_depth"] for r in rows if r["kind"] == "oat"} >= {"2", "64"}
    s = json.loads((out / "summary.json").read_text())
    assert [c["key"] for c in s["constants"]] == only
    assert set(s) == set(S.SUMMARY_DOC) and s["provenance"]["config"]["display"]["width"] == 160
    # timing only: no frame images, only the charts and the two files
    assert sorted(p.name for p in out.iterdir()) == sorted(
        ["results.csv", "summary.json"] + [f"tornado-{fig}.png" for fig in S.FIGURES])
    # the paper states no ratio: the claim's factor is a threshold, not a paper value
    assert s["figures"]["visa_to_overall"]["paper"] is None and s["claim"]["threshold"] == 4.0
    assert s["figures"]["visa_polygons_per_s"]["paper"] == 2.4e6
    assert s["points"] == len(rows) and s["failed"] == 0
    joint = [r for r in rows if r["kind"] == "joint"]
    for fig in S.FIGURES:
        f = s["figures"][fig]
        vals = [float(r[fig]) for r in rows]
        assert f["envelope"] == [min(vals), max(vals)]
        assert f["envelope"][0] <= f["baseline"] <= f["envelope"][1]
        # the band: 5-95 % of the joint samples, inside the envelope
        assert f["band"] == pytest.approx(list(np.quantile([float(r[fig]) for r in joint], [0.05, 0.95])))
        assert f["envelope"][0] <= f["band"][0] <= f["band"][1] <= f["envelope"][1]
        assert (out / f"tornado-{fig}.png").read_bytes()[:8] == PNG
    v = s["figures"]["visa_polygons_per_s"]
    assert v["moves_most"] in ("visa.si_clocks_per_scanline", "visa.si_fifo_depth")
    assert v["envelope"][0] < v["envelope"][1]
    # no VISA constant moves the link's figure; MANNA's setup cycles do not move VISA alone
    assert s["figures"]["paramsets_per_link_s"]["envelope"][0] == s["figures"]["paramsets_per_link_s"]["envelope"][1]
    tor = {t["key"]: t for t in v["tornado"]}
    assert tor["manna.cycles_setup"]["swing"] == 0.0
    share = sum(r["bottleneck"] == "link" and float(r["visa_to_overall"]) > 4 for r in joint) / 2
    assert s["claim_share"] == pytest.approx(share) and s["claim_samples"] == 2
    assert s["claim_share_ci"] == pytest.approx(list(B.wilson(round(share * 2), 2)))
    assert [r["claim"] == "True" for r in joint] == [S.claim_holds(
        {"bottleneck": r["bottleneck"], "visa_to_overall": float(r["visa_to_overall"])}) for r in joint]
    # deterministic: a joint point run again gives the same figures
    j = joint[0]
    sets = [f"{c['key']}={j[c['key']]}" for c in s["constants"]]
    again = S.point_row(MONO, SMALL, "joint", "again", sets, 1)
    for fig in S.FIGURES:
        assert again[fig] == float(j[fig]), fig


def test_failed_point_is_a_row(tmp_path):
    row = S.point_row(MONO, SMALL, "oat", "x", ["visa.bank_fifo=0"], 1)
    assert "visa.bank_fifo" in row["error"]
    assert row["config"] == "" and "polygons_per_s" not in row


@pytest.mark.parametrize("row, holds", [
    ({"bottleneck": "link", "visa_to_overall": 4.6}, True),
    ({"bottleneck": "link", "visa_to_overall": 4.0}, False),        # more than four times
    ({"bottleneck": "link", "visa_to_overall": 3.07}, False),
    ({"bottleneck": "manna", "visa_to_overall": 6.0}, False),       # the link does not limit
    ({"bottleneck": "link", "visa_to_overall": float("nan")}, False),
    ({"error": "boom"}, False),
])
def test_claim_holds_only_when_both_halves_do(row, holds):
    assert S.claim_holds(row) is holds


def test_every_swept_constant_has_a_unit_for_its_tornado_label():
    """The tornado charts label each constant's ends in its unit: the study's
    own assumptions are in the registry the study reads units from."""
    from mannavisa.studies.constants import model_constants as all_constants
    units = {r["key"]: r["unit"] for r in all_constants()}
    for c in B.assumed():
        assert c.key in units, c.key
