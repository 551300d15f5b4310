"""The docs stand on their own and match the code: docs/config.md and
docs/outputs.md hold what the schema and the commands write (their
generated blocks are what mannavisa.docgen makes, and every key a command
writes is listed); `mannavisa keys`; provenance in every output."""
from __future__ import annotations

import csv
import json
import re
import subprocess
from pathlib import Path

import pytest

import runutil as U
from mannavisa import __version__, docgen
from mannavisa.cli import main
from mannavisa.config import SCHEMA, key_rows, load_config
from mannavisa.provenance import git_commit
from mannavisa.stats import CHANNEL_KEYS, FRAME_KEYS, PROVENANCE_KEYS, TOP_KEYS
from mannavisa.studies import bandwidth as BW
from visa.shading import NAMES

ROOT = U.ROOT
TINY = ["display.width=48", "display.height=40"]


@pytest.mark.parametrize("doc", list(docgen.BLOCKS))
def test_generated_blocks_match_the_code(doc):
    text = (ROOT / doc).read_text()
    assert docgen.expected(doc, text) == text, f"{doc} is stale: run python -m mannavisa.docgen"


def test_config_doc_lists_every_key_and_where_polygon_pixels_is_ignored():
    text = (ROOT / "docs/config.md").read_text()
    for path in SCHEMA:
        assert f"| `{path}` |" in text, path
    row = next(ln for ln in text.splitlines() if ln.startswith("| `scene.polygon_pixels` |"))
    assert "built-in scene" in row and "ignored for a .obj/.ply mesh" in row
    assert "**`scene.polygon_pixels` is ignored for mesh files**" in text
    for part in ("## Meshes and their scale", "## Camera", "## Outputs", "## Stereo", "## Look-around",
                 "## Studies"):
        assert part in text


def test_docs_stand_on_their_own():
    """No pointer out of the repository (the paper's digest, this machine's
    paths); the paper's facts are in docs/paper.md with section numbers."""
    for p in sorted((ROOT / "docs").glob("*.md")) + [ROOT / "README.md"]:
        text = p.read_text()
        assert "VISA-FACTS" not in text and "../shared" not in text and "/work/" not in text, p.name
    paper = (ROOT / "docs/paper.md").read_text()
    for sec in ("sec. 2", "sec. 3.1", "sec. 3.2", "sec. 3.3", "sec. 4", "sec. 5", "sec. 6", "sec. 7"):
        assert sec in paper, sec
    assert "(paper.md)" in (ROOT / "docs/models.md").read_text()


def test_keys_lists_the_schema(capsys):
    assert main(["keys"]) == 0
    out = capsys.readouterr().out
    for path, kind, default, rng, doc in key_rows():
        sec, _, leaf = path.partition("[]")[0].rpartition(".")
        assert f"[{sec}]" in out
        assert doc in out
    assert main(["keys", "camera"]) == 0
    cam = capsys.readouterr().out
    assert cam.startswith("[camera]\n  fit = ") and "[scene]" not in cam
    # every camera key, and the keys of each camera.keys[] entry
    assert cam.count("\n      ") == sum(1 + len(k.items or {}) for p, k in SCHEMA.items() if p.startswith("camera."))
    assert "keys[].eye = (required)" in cam
    assert main(["keys", "camra"]) == 2
    assert "did you mean 'camera'?" in capsys.readouterr().err


def test_version(capsys):
    with pytest.raises(SystemExit) as ei:
        main(["--version"])
    assert ei.value.code == 0
    line = capsys.readouterr().out.strip()
    assert line.startswith(f"mannavisa {__version__}")
    g = git_commit()
    if g is not None:
        assert f"(commit {g[0][:12]}" in line


def _written_keys(tmp_path, capsys):
    """Top-level, provenance and channel keys of render (every shading
    method) and run stats.json files."""
    top, prov, chan, frame = set(), set(), set(), {"render": set(), "run": set()}
    runs = [["render", "--set", f"visa.shading={m}"] for m in NAMES] + [["run", "--embedded"]]
    for i, r in enumerate(runs):
        out = tmp_path / f"o{i}"
        assert main([r[0], "--out", str(out), *r[1:], *[a for s in TINY for a in ("--set", s)]]) == 0
        st = json.loads((out / "stats.json").read_text())
        top |= set(st)
        prov |= set(st["provenance"])
        for fr in st["per_frame"]:
            frame[r[0]] |= set(fr)
            for ch in fr["channels"].values():
                chan |= set(ch)
    capsys.readouterr()
    return top, prov, chan, frame


def test_every_key_written_is_documented(tmp_path, capsys):
    top, prov, chan, frame = _written_keys(tmp_path, capsys)
    assert top == set(TOP_KEYS)
    for cmd, keys in frame.items():      # per_frame[]: each command writes what FRAME_KEYS says
        assert keys == {k for k, (c, _) in FRAME_KEYS.items() if c in ("both", cmd)}, cmd
    assert prov == set(PROVENANCE_KEYS)
    assert chan <= set(CHANNEL_KEYS), sorted(chan - set(CHANNEL_KEYS))
    assert set(CHANNEL_KEYS) <= chan, sorted(set(CHANNEL_KEYS) - chan)   # nothing documented that is never written


def test_stats_and_csv_record_version_commit_and_config(tmp_path, capsys):
    out = tmp_path / "r"
    assert main(["render", U.config("mono"), "--out", str(out), *[a for s in TINY for a in ("--set", s)]]) == 0
    st = json.loads((out / "stats.json").read_text())["provenance"]
    assert st["mannavisa"] == __version__
    if (ROOT / ".git").exists():
        head = subprocess.run(["git", "-C", str(ROOT), "rev-parse", "HEAD"], capture_output=True, text=True)
        assert st["commit"] == head.stdout.strip()
        assert isinstance(st["modified"], bool)
    assert st["config_file"] == U.config("mono") and st["overrides"] == TINY
    # the resolved config: every key, and the same as config.toml
    assert st["config"] == load_config(out / "config.toml") == load_config(U.config("mono"), TINY)
    rows = BW.bandwidth_study(U.config("mono"), tmp_path / "bw", ["system.manna_nodes=2,4"], TINY,
                              frames=1, jobs=1, chart=False)
    with open(tmp_path / "bw" / "results.csv", newline="") as f:
        data = list(csv.DictReader(f))
    for r, d in zip(rows, data):
        assert d["mannavisa"] == __version__
        assert d["commit"].split("+")[0] == (st["commit"] or "")
        assert json.loads(d["config"]) == load_config(U.config("mono"), TINY + [f"system.manna_nodes={r['system.manna_nodes']}"])
    # the header is the swept key and the documented columns (docs/outputs.md)
    assert list(data[0]) == ["system.manna_nodes", *BW.RESULT_DOC]
