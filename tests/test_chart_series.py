"""mannavisa.studies.charts: which sweep key is the chart's x axis and
which names its lines.  A text key (system.setup = manna | dedicated,
system.decomposition = channels | tiles | depth) swept with a numeric one
gives one line per text value against the numeric key, whichever order
the --sweep options came in; the bottlenecks "setup" and "compositing"
have their own markers.  Synthetic rows: no emulation runs."""
from __future__ import annotations

from pathlib import Path

import pytest

from mannavisa.config import load_config
from mannavisa.studies import bandwidth as BW
from mannavisa.studies import charts as CH

MONO = str(Path(__file__).resolve().parents[1] / "configs" / "mono.toml")
PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
BWK, SETUP, DEC = "system.link_bandwidth", "system.setup", "system.decomposition"


def _row(point: dict, pps: float, bott: str, nch: int = 1, error: str = "") -> dict:
    return {**point, "polygons_per_s": pps, "frames_per_s": pps / 5000, "bottleneck": bott,
            "link_bound_polygons_per_s": nch * 50e6 / 96, "channels": nch, "topology": "single",
            "error": error}


# per architecture: bandwidth -> (polygons/s, bottleneck)
SETUP_POINTS = {
    "manna": {"25e6": (2.6e5, "link"), "50e6": (5.2e5, "link"), "100e6": (6e5, "manna")},
    "dedicated": {"25e6": (2.6e5, "link"), "50e6": (8e5, "setup"), "100e6": (8e5, "setup")},
}


def _setup_rows(text_first: bool = True) -> list[dict]:
    """Rows in the order bandwidth_study gives them (the first key varies fastest)."""
    if text_first:
        return [_row({SETUP: s, BWK: b}, *SETUP_POINTS[s][b])
                for b in ("25e6", "50e6", "100e6") for s in ("manna", "dedicated")]
    return [_row({BWK: b, SETUP: s}, *SETUP_POINTS[s][b])
            for s in ("manna", "dedicated") for b in ("25e6", "50e6", "100e6")]


def _valid_png(path: Path):
    data = path.read_bytes()
    assert data[:8] == PNG_MAGIC and len(data) > 10_000


@pytest.fixture
def drawn(monkeypatch):
    """What plot_sweep drew: its figure's lines, points and legends, read
    just before the figure is closed."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    seen = {}
    real_close = plt.close

    def keep(fig):
        ax, axf = fig.axes[0], fig.axes[1]
        seen["lines"] = {l.get_label(): list(l.get_xdata()) for l in ax.get_lines()
                         if not l.get_label().startswith("_")}
        seen["xlabel"] = axf.get_xlabel()
        seen["legend"] = [t.get_text() for leg in fig.legends for t in leg.get_texts()]
        seen["legend_titles"] = [leg.get_title().get_text() for leg in fig.legends]
        seen["markers"] = {}
        for leg in fig.legends:
            for h, t in zip(leg.legend_handles if hasattr(leg, "legend_handles") else leg.legendHandles,
                            leg.get_texts()):
                if t.get_text().startswith("bottleneck: "):
                    seen["markers"][t.get_text()[12:]] = (h.get_marker(), h.get_color())
        seen["title"] = ax.get_title()
        real_close(fig)
    monkeypatch.setattr(plt, "close", keep)
    return seen


# --- which key is x -------------------------------------------------------------

def test_a_text_key_names_the_series_whatever_the_order():
    rows = _setup_rows(text_first=True)
    assert CH.chart_keys([SETUP, BWK], rows) == [BWK, SETUP]
    assert CH.chart_keys([BWK, SETUP], _setup_rows(text_first=False)) == [BWK, SETUP]
    rows = [_row({DEC: d, "system.manna_nodes": n}, 1e5 * int(n), "manna")
            for n in ("4", "8") for d in ("channels", "tiles", "depth")]
    assert CH.chart_keys([DEC, "system.manna_nodes"], rows) == ["system.manna_nodes", DEC]


def test_other_sweeps_keep_their_order():
    one = [_row({SETUP: s}, 5e5, "link") for s in ("manna", "dedicated")]
    assert CH.chart_keys([SETUP], one) == [SETUP]
    two_numeric = [_row({"system.manna_nodes": n, BWK: b}, 5e5, "link")
                   for b in ("25e6", "50e6") for n in ("4", "8")]
    assert CH.chart_keys(["system.manna_nodes", BWK], two_numeric) == ["system.manna_nodes", BWK]
    assert CH.chart_keys([BWK, "system.manna_nodes"], two_numeric) == [BWK, "system.manna_nodes"]
    two_text = [_row({SETUP: s, "system.output": o}, 5e5, "link")
                for o in ("mono", "stereo") for s in ("manna", "dedicated")]
    assert CH.chart_keys([SETUP, "system.output"], two_text) == [SETUP, "system.output"]
    assert CH.chart_keys(["system.output", SETUP], two_text) == ["system.output", SETUP]
    # the parameter set layouts sit on a numeric axis (their bytes): two numeric axes
    layouts = [_row({"visa.paramset_layout": v, BWK: b}, 5e5, "link")
               for b in ("25e6", "50e6") for v in ("compact", "default", "wide")]
    assert CH.chart_keys(["visa.paramset_layout", BWK], layouts) == ["visa.paramset_layout", BWK]
    # ... with a true/false key, the layouts stay on x (as before)
    flags = [_row({"visa.paramset_layout": v, "system.rm_every_frame": f}, 5e5, "link")
             for f in ("false", "true") for v in ("compact", "default", "wide")]
    assert CH.chart_keys(["visa.paramset_layout", "system.rm_every_frame"], flags) == \
        ["visa.paramset_layout", "system.rm_every_frame"]


def test_series_of_a_text_first_sweep_is_one_line_per_architecture():
    rows = _setup_rows(text_first=True)
    series = CH.series_of(rows, [SETUP, BWK])
    assert list(series) == ["manna", "dedicated"]
    for s, rs in series.items():
        assert [r[BWK] for r in rs] == ["25e6", "50e6", "100e6"]
        assert all(r[SETUP] == s for r in rs)
    # the same lines when the numeric key came first
    other = CH.series_of(_setup_rows(text_first=False), [BWK, SETUP])
    assert {s: [r[BWK] for r in rs] for s, rs in other.items()} == \
        {s: [r[BWK] for r in rs] for s, rs in series.items()}


def test_knees_run_along_the_numeric_key_per_architecture():
    rows = _setup_rows(text_first=True)
    got = [(sk, a[BWK], b[BWK], a["bottleneck"], b["bottleneck"]) for sk, a, b in CH.knees(rows, [SETUP, BWK])]
    assert got == [("manna", "50e6", "100e6", "link", "manna"),
                   ("dedicated", "25e6", "50e6", "link", "setup")]
    lines = BW.knee(rows, [SETUP, BWK])
    assert lines == [
        "knee (system.setup=manna): the bottleneck moves from link to manna between "
        "system.link_bandwidth=50 MB/s (520 K/s) and system.link_bandwidth=100 MB/s (600 K/s)",
        "knee (system.setup=dedicated): the bottleneck moves from link to setup between "
        "system.link_bandwidth=25 MB/s (260 K/s) and system.link_bandwidth=50 MB/s (800 K/s)"]


# --- the chart ------------------------------------------------------------------

def test_new_bottlenecks_have_their_own_marker_and_colour():
    assert {"setup", "compositing"} <= set(CH.STYLE)
    markers = [m for m, _ in CH.STYLE.values()]
    colours = [c for _, c in CH.STYLE.values()]
    assert len(set(markers)) == len(markers) and len(set(colours)) == len(colours)


def test_text_first_chart_draws_a_line_per_architecture(tmp_path, drawn):
    base = load_config(MONO)
    rows = _setup_rows(text_first=True)
    CH.plot_sweep(tmp_path / "t.png", [SETUP, BWK], rows, base, MONO)
    _valid_png(tmp_path / "t.png")
    # x: the link bandwidth in MB/s, one line per value of system.setup
    assert drawn["lines"] == {"manna": [25.0, 50.0, 100.0], "dedicated": [25.0, 50.0, 100.0]}
    assert drawn["xlabel"] == CH.axis_label(BWK)
    assert "link bandwidth" in drawn["title"]
    assert CH.axis_label(SETUP) in drawn["legend_titles"]
    assert {"manna", "dedicated", "bottleneck: link", "bottleneck: manna",
            "bottleneck: setup"} <= set(drawn["legend"])
    assert drawn["markers"]["setup"] == CH.STYLE["setup"]


def test_chart_of_setup_and_compositing_bottlenecks(tmp_path, drawn):
    base = load_config(MONO)
    pts = {"channels": ("visa", "visa", "visa"), "tiles": ("link", "setup", "setup"),
           "depth": ("link", "compositing", "compositing")}
    rows = [_row({DEC: d, BWK: b}, (i + 1) * 3e5, pts[d][i])
            for i, b in enumerate(("25e6", "50e6", "100e6")) for d in pts]
    rows.append(_row({DEC: "depth", BWK: "200e6"}, 0, "", error="ValueError: synthetic"))
    CH.plot_sweep(tmp_path / "d.png", [DEC, BWK], rows, base, MONO)
    _valid_png(tmp_path / "d.png")
    assert set(drawn["lines"]) == {"channels", "tiles", "depth"}
    assert drawn["lines"]["depth"] == [25.0, 50.0, 100.0]       # the failed point is a cross, not a line
    for k in ("setup", "compositing", "visa", "link"):
        assert f"bottleneck: {k}" in drawn["legend"]
        assert drawn["markers"][k] == CH.STYLE[k]
    assert "point failed (see results.csv)" in drawn["legend"]
