"""Every model constant's provenance (paper / derived / assumed), kept beside
its config key (mannavisa.config SCHEMA prov, FIXED), the table
docs/models.md shows and `mannavisa study constants [--json]`."""
from __future__ import annotations

import json
import re
from pathlib import Path

import pytest

from mannavisa.cli import main
from mannavisa.config import FIXED, PROVENANCES, SCHEMA, load_config, model_constants
from mannavisa.studies import constants as C

DOCS = Path(__file__).resolve().parents[1] / "docs"
#: keys of the model's sections that are choices of the user, not constants
CHOICES = {"visa.shading", "visa.local_viewer", "visa.rm_lazy", "visa.dirty_phong_pixels",
           "system.output", "system.channels", "system.manna_nodes", "system.topology",
           "system.grow_clusters", "system.rm_every_frame"}


def test_every_model_key_has_a_provenance():
    for k, key in SCHEMA.items():
        if k.split(".")[0] in ("visa", "system", "manna") and k not in CHOICES:
            assert key.prov is not None, f"{k}: no provenance"
        if key.prov is not None:
            assert k not in CHOICES


@pytest.mark.parametrize("row", model_constants(), ids=lambda r: r["key"])
def test_provenance_is_complete(row):
    assert row["provenance"] in PROVENANCES
    assert len(row["source"]) > 20
    if row["provenance"] == "paper":
        assert re.search(r"sec\. \d|Figure \d", row["source"]), row["source"]
    if row["provenance"] == "derived":
        # which paper figure, by which arithmetic
        assert re.search(r"sec\. \d|Figure \d", row["source"])
        assert re.search(r"=\s*\d|\d\s*[/x-]\s*\d", row["source"]), row["source"]
    if row["provenance"] == "assumed":
        lo, hi, v = row["lo"], row["hi"], row["value"]
        assert lo is not None and hi is not None and lo <= v <= hi and lo < hi
        assert re.search(r"\b(lo|hi)\b", row["source"]), row["source"]      # why the range ends
        if row["config_key"]:
            key = SCHEMA[row["key"]]
            for end in (lo, hi):      # both ends are values the config takes
                assert key.check is None or key.check(end) is None, (row["key"], end)
    else:
        assert "lo" not in row and "hi" not in row


def test_fixed_values_are_the_layers_own():
    from manna.node import RM_WORD
    from network.model.topology import PAPER_PORTS
    from visa.framebuffer import BANKS
    from visa.renderer import RM_SLOTS, VisaRenderer
    assert FIXED["visa.banks"][0] == BANKS == 8
    assert FIXED["network.crossbar_ports"][0] == PAPER_PORTS == 16
    assert FIXED["visa.rm_maps"][0] == RM_SLOTS == 8
    assert FIXED["manna.rm_word_bytes"][0] == RM_WORD == 2
    assert FIXED["visa.fcm_segments"][0] == 255
    r = VisaRenderer(load_config(None, ["display.width=8", "display.height=8"]))
    assert r.t_bank == FIXED["visa.bank_busy"][0] * r.t_fbw == 200_000


def test_docs_show_the_registry():
    """docs/models.md holds the generated tables verbatim (regenerate with
    `mannavisa study constants --markdown`)."""
    doc = (DOCS / "models.md").read_text()
    table = C.markdown()
    assert table in doc
    for r in model_constants():
        assert f"`{r['key']}`" in table


def test_cli_study_constants_json(capsys):
    assert main(["study", "constants", "--json"]) == 0
    rows = json.loads(capsys.readouterr().out)
    assert isinstance(rows, list) and len(rows) == len(model_constants())
    keys = {r["key"] for r in rows}
    assert {"visa.si_clocks_per_scanline", "visa.si_fifo_depth", "visa.t_pixel", "visa.bank_busy"} <= keys
    for r in rows:
        assert {"key", "value", "provenance", "source"} <= set(r)
        assert ("lo" in r and "hi" in r) == (r["provenance"] == "assumed")
    by = {r["key"]: r for r in rows}
    assert by["visa.t_pixel"]["provenance"] == "derived" and "0.1 ms" in by["visa.t_pixel"]["source"]
    assert by["visa.bank_fifo"]["provenance"] == "assumed"
    assert "2.4" not in by["visa.bank_fifo"]["source"]          # not set from the 2.4 M figure
    assert main(["study", "constants"]) == 0
    text = capsys.readouterr().out
    assert "visa.si_fifo_depth" in text and "assumed" in text
    assert main(["study", "constants", "--markdown"]) == 0
    assert capsys.readouterr().out == C.markdown()


def test_fmt_units():
    assert C.fmt(20e-9, "s") == "20 ns" and C.fmt(1e-6, "s") == "1 us" and C.fmt(50e-6, "s") == "50 us"
    assert C.fmt(50e6, "B/s") == "50 MB/s" and C.fmt(40e6, "Hz") == "40 MHz" and C.fmt(4, "clocks") == "4 clocks"
