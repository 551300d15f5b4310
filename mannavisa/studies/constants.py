"""``mannavisa study constants [--json] [--markdown]``: every model
constant with its provenance, from the one registry (the ``prov`` of each
key in mannavisa.config.SCHEMA and mannavisa.config.FIXED), then the
study's own assumptions (studies.assumptions: the test scene and machine
the paper's figures were measured on); each assumed one with its range and
prior.  The tables
in docs/models.md are ``markdown()``, written there by mannavisa.docgen
(tests/test_docs.py holds them equal)."""
from __future__ import annotations

import json

from ..config import model_constants as _model_constants
from .assumptions import DISPLAYS, rows as _assumption_rows

GROUPS = ("rendering processor", "shader", "Z-filter", "frame buffer", "MANNA", "network",
          "setup processor", "compositing", "test set-up")


def model_constants() -> list[dict]:
    """The model constants and the study's assumptions, one list."""
    return _model_constants() + _assumption_rows()


def prior_text(r: dict) -> str:
    """An assumed constant's prior in words: 'triangular, peak 2: why'."""
    p = r.get("prior") or "uniform"
    if p in ("triangular", "log-triangular") and r.get("mode") is not None:
        p += f", peak {fmt(r['mode'], r['unit'])}"
    if p == "levels":
        lv = r["levels"]
        name = (lambda v: DISPLAYS.get(int(v), fmt(v, r["unit"]))) if r["unit"] == "pixels" else \
            (lambda v: fmt(float(f"{v:.3g}"), r["unit"]))
        if len(lv) > 5:
            p = f"{len(lv)} levels {name(lv[0][0])} .. {name(lv[-1][0])}"
        else:
            p = "levels " + ", ".join(name(v) + (f" (weight {w:g})" if w != 1 else "") for v, w in lv)
    if r.get("prior_why"):
        p += ": " + r["prior_why"]
    return p


def fmt(value, unit: str) -> str:
    """A constant's value in its unit: 2e-08 s -> 20 ns, 5e7 B/s -> 50 MB/s."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        return str(value)
    if unit == "s":
        for scale, name in ((1e-9, "ns"), (1e-6, "us"), (1e-3, "ms")):
            if abs(value) < scale * 999.5 or name == "ms":
                return f"{value / scale:g} {name}"
    if unit == "B/s":
        return f"{value / 1e6:g} MB/s"
    if unit == "Hz":
        return f"{value / 1e6:g} MHz"
    v = f"{value:g}" if isinstance(value, float) else str(value)
    return f"{v} {unit}".strip()


def shown(row: dict) -> str:
    return row["shown"] or fmt(row["value"], row["unit"])


def json_rows() -> list[dict]:
    """The JSON of `study constants --json`: key, value, provenance, source,
    lo and hi (assumed only), unit, group, config_key, timing."""
    out = []
    for r in model_constants():
        d = {k: r[k] for k in ("key", "value", "provenance", "source")}
        if r["provenance"] == "assumed":
            d["lo"], d["hi"] = r["lo"], r["hi"]
            d.update(prior=r.get("prior"), mode=r.get("mode"), levels=r.get("levels"),
                     prior_why=r.get("prior_why"))
        d.update(unit=r["unit"], group=r["group"], config_key=r["config_key"], timing=r["timing"],
                 study=bool(r.get("study")))
        out.append(d)
    return out


def _cell(text: str) -> str:
    return text.replace("|", "\\|")


def markdown() -> str:
    """One table per group (rendering processor, shader, Z-filter, frame
    buffer, MANNA, network): docs/models.md's generated block."""
    rows = model_constants()
    out = []
    for g in GROUPS:
        sel = [r for r in rows if r["group"] == g]
        if not sel:
            continue
        out += ([""] if out else []) + [f"**{g}**", "", "| constant | value | provenance | source | range | prior |",
                                        "|---|---|---|---|---|---|"]
        for r in sel:
            name = f"`{r['key']}`" + ("" if r["config_key"] else " (study)" if r.get("study") else " (fixed)")
            rng = (f"{fmt(r['lo'], r['unit'])} .. {fmt(r['hi'], r['unit'])}"
                   if r["provenance"] == "assumed" else "")
            pri = prior_text(r) if r["provenance"] == "assumed" else ""
            out.append(f"| {name} | {_cell(shown(r))} | {r['provenance']} | {_cell(r['source'])} | {rng} | "
                       f"{_cell(pri)} |")
    missing = [r["key"] for r in rows if r["group"] not in GROUPS]
    if missing:
        raise ValueError(f"constants without a known group: {missing}")
    return "\n".join(out)


def text() -> str:
    """The plain-text listing of `study constants`."""
    rows = model_constants()
    w = max(len(r["key"]) for r in rows)
    lines = []
    for g in GROUPS:
        lines.append(f"{g}:")
        for r in (r for r in rows if r["group"] == g):
            rng = (f"  [{fmt(r['lo'], r['unit'])} .. {fmt(r['hi'], r['unit'])}]"
                   if r["provenance"] == "assumed" else "")
            lines.append(f"  {r['key']:<{w}}  {shown(r):<22}  {r['provenance']:<8}{rng}")
            lines.append(f"  {'':<{w}}  {r['source']}")
            if r["provenance"] == "assumed":
                lines.append(f"  {'':<{w}}  prior: {prior_text(r)}")
    return "\n".join(lines)


def dumps() -> str:
    return json.dumps(json_rows(), indent=2)
