"""Every model constant's provenance (paper / derived / assumed), kept beside
its config key (mannavisa.config SCHEMA prov, FIXED), the table
docs/models.md shows and `mannavisa study constants [--json]`."""
from __future__ import annotations

import dataclasses
import json
import re
from pathlib import Path

import pytest

from mannavisa import docgen
from mannavisa.cli import main
from mannavisa.config import FIXED, PROVENANCES, SCHEMA, load_config, model_constants
from mannavisa.studies import constants as C
from mannavisa.studies.assumptions import ASSUMPTIONS

DOCS = Path(__file__).resolve().parents[1] / "docs"
#: keys of the model's sections that are choices of the user, not constants
CHOICES = {"visa.shading", "visa.local_viewer", "visa.rm_lazy", "visa.dirty_phong_pixels",
           "system.output", "system.channels", "system.manna_nodes", "system.topology",
           "system.grow_clusters", "system.rm_every_frame", "system.setup", "system.decomposition",
           "system.visa_ports",
           # the texture unit (sec. 7's what-if, never built): its design parameters are the
           # user's choice, no figure of the paper or of a built machine stands behind them
           "visa.texture_interp", "visa.texture_banks", "visa.t_texel", "visa.texture_memory_kb"}


def test_every_model_key_has_a_provenance():
    for k, key in SCHEMA.items():
        if k.split(".")[0] in ("visa", "system", "manna") and k not in CHOICES:
            assert key.prov is not None, f"{k}: no provenance"
        if key.prov is not None:
            assert k not in CHOICES


def problems(row: dict) -> list[str]:
    """What is missing from a constant's provenance (empty: complete)."""
    out = []
    src = row.get("source") or ""
    kind = row.get("provenance")
    if kind not in PROVENANCES:
        out.append(f"provenance {kind!r}")
    if len(src) <= 20:
        out.append("source too short")
    if kind in ("paper", "derived") and not re.search(r"sec\. \d|Figure \d", src):
        out.append("no section or figure of the paper")
    if kind == "derived" and not re.search(r"=\s*\d|\d\s*[/x-]\s*\d", src):
        out.append("no arithmetic")               # from which figure, by which arithmetic
    if kind == "assumed":
        lo, hi, v = row.get("lo"), row.get("hi"), row.get("value")
        if lo is None or hi is None:
            out.append("no range")
        elif not (lo <= v <= hi and lo < hi):
            out.append(f"value {v} outside or range empty {lo} .. {hi}")
        if not re.search(r"\b(lo|hi)\b", src):
            out.append("no reason for the range's ends")
        if row.get("config_key") and lo is not None and hi is not None:
            key = SCHEMA[row["key"]]
            for end in (lo, hi):      # both ends are values the config takes
                if key.check is not None and key.check(end) is not None:
                    out.append(f"the config refuses {end}")
    elif "lo" in row or "hi" in row:
        out.append("a range on a constant that is not assumed")
    return out


@pytest.mark.parametrize("row", model_constants(), ids=lambda r: r["key"])
def test_provenance_is_complete(row):
    assert problems(row) == []


GOOD = {"key": "visa.si_fifo_depth", "value": 16, "provenance": "assumed", "config_key": True,
        "source": "a FIFO of sixteen spans; lo 2 the least, hi 256 a FIFO chip", "lo": 2, "hi": 256}


@pytest.mark.parametrize("slip, drop, why", [
    ({"provenance": "guessed"}, (), "provenance"),
    ({"provenance": "paper", "source": "the paper says so, somewhere in it"}, ("lo", "hi"), "section"),
    ({"provenance": "derived", "source": "sec. 5: from the initialisation time"}, ("lo", "hi"), "arithmetic"),
    ({"provenance": "paper", "source": "sec. 3.2: sixteen entries, stated"}, (), "not assumed"),
    ({}, ("lo",), "no range"),
    ({"value": 512}, (), "outside"),
    ({"lo": 16, "hi": 16}, (), "range empty"),
    ({"source": "a FIFO of sixteen spans, a common part"}, (), "reason for the range"),
    ({"lo": 0}, (), "refuses 0"),
])
def test_provenance_check_catches_planted_slips(slip, drop, why):
    """The check above fails on each way a provenance can be incomplete."""
    assert problems(GOOD) == []
    row = {k: v for k, v in {**GOOD, **slip}.items() if k not in drop}
    assert any(why in p for p in problems(row)), problems(row)


def test_fixed_values_are_the_layers_own():
    from manna.node import RM_WORD
    from network.model.topology import PAPER_PORTS
    from visa.framebuffer import BANKS
    from visa.renderer import RM_SLOTS, FastVisa
    assert FIXED["visa.banks"][0] == BANKS == 8
    assert FIXED["network.crossbar_ports"][0] == PAPER_PORTS == 16
    assert FIXED["visa.rm_maps"][0] == RM_SLOTS == 8
    assert FIXED["manna.rm_word_bytes"][0] == RM_WORD == 2
    assert FIXED["visa.fcm_segments"][0] == 255
    r = FastVisa(load_config(None, ["display.width=8", "display.height=8"]))
    assert r.t_bank == FIXED["visa.bank_busy"][0] * r.t_fbw == 200_000


def test_docs_show_the_registry():
    """docs/models.md holds the generated tables verbatim, in the block
    mannavisa.docgen writes (regenerate: python -m mannavisa.docgen)."""
    doc = (DOCS / "models.md").read_text()
    table = C.markdown()
    assert docgen.BLOCKS["docs/models.md"]["model constants"] is C.markdown
    assert docgen.expected("docs/models.md", doc) == doc
    assert f"{docgen.BEGIN.format(name='model constants')}\n{table}\n" in doc
    for r in model_constants():
        assert f"`{r['key']}`" in table


def test_a_stale_constant_table_is_caught(monkeypatch, tmp_path, capsys):
    """Code and doc cannot drift: a default changed in the schema, or a
    value edited in the doc, makes docgen --check fail."""
    doc = (DOCS / "models.md").read_text()
    edited = doc.replace("| `visa.si_fifo_depth` | 16 spans |", "| `visa.si_fifo_depth` | 8 spans |")
    assert edited != doc and docgen.expected("docs/models.md", edited) == doc
    monkeypatch.setitem(SCHEMA, "visa.si_fifo_depth", dataclasses.replace(SCHEMA["visa.si_fifo_depth"], default=32))
    assert "| `visa.si_fifo_depth` | 32 spans |" in C.markdown()
    assert docgen.expected("docs/models.md", doc) != doc
    for rel in docgen.BLOCKS:
        (tmp_path / rel).parent.mkdir(parents=True, exist_ok=True)
        (tmp_path / rel).write_text((DOCS.parent / rel).read_text())
    monkeypatch.setattr(docgen, "ROOT", tmp_path)
    assert docgen.main(["--check"]) == 1
    assert "docs/models.md" in capsys.readouterr().err
    assert docgen.main([]) == 0 and docgen.main(["--check"]) == 0      # rewritten
    assert "| `visa.si_fifo_depth` | 32 spans |" in (tmp_path / "docs/models.md").read_text()


def test_cli_study_constants_json(capsys):
    assert main(["study", "constants", "--json"]) == 0
    rows = json.loads(capsys.readouterr().out)
    # the model's constants, then the study's own assumptions (studies.assumptions)
    assert isinstance(rows, list) and len(rows) == len(model_constants()) + len(ASSUMPTIONS)
    assert [r["key"] for r in rows][-len(ASSUMPTIONS):] == list(ASSUMPTIONS)
    keys = {r["key"] for r in rows}
    assert {"visa.si_clocks_per_scanline", "visa.si_fifo_depth", "visa.t_pixel", "visa.bank_busy"} <= keys
    for r in rows:
        assert {"key", "value", "provenance", "source"} <= set(r)
        assert ("lo" in r and "hi" in r) == (r["provenance"] == "assumed")
    by = {r["key"]: r for r in rows}
    assert by["visa.t_pixel"]["provenance"] == "derived" and "0.1 ms" in by["visa.t_pixel"]["source"]
    assert by["visa.bank_fifo"]["provenance"] == "assumed"
    assert "2.4" not in by["visa.bank_fifo"]["source"]          # not set from the 2.4 M figure
    # every assumed constant names its prior and why
    for r in rows:
        if r["provenance"] == "assumed":
            assert r["prior"] in ("uniform", "log-uniform", "triangular", "log-triangular", "levels"), r["key"]
            assert r["prior_why"], r["key"]
    assert main(["study", "constants"]) == 0
    text = capsys.readouterr().out
    assert "visa.si_fifo_depth" in text and "assumed" in text
    assert main(["study", "constants", "--markdown"]) == 0
    assert capsys.readouterr().out == C.markdown()


def test_fmt_units():
    assert C.fmt(20e-9, "s") == "20 ns" and C.fmt(1e-6, "s") == "1 us" and C.fmt(50e-6, "s") == "50 us"
    assert C.fmt(50e6, "B/s") == "50 MB/s" and C.fmt(40e6, "Hz") == "40 MHz" and C.fmt(4, "clocks") == "4 clocks"
