"""The config as text: the TOML emitter (dump_toml, dump_config: load_config
of its output gives the config back), and the schema for people
(`mannavisa keys`, docs/config.md: key_rows, keys_table, keys_markdown)."""
from __future__ import annotations

import copy
import datetime
import math
import re
from typing import Any

from mannavisa.errors import ConfigError

from .constraints import REQUIRED, _suggest
from .schema import Key, SCHEMA, _sections
from .checks import SINGLE_MESH_KEYS


# --- TOML emitter -------------------------------------------------------------

_BARE_KEY = re.compile(r"[A-Za-z0-9_-]+")
_ESCAPES = {'"': '\\"', "\\": "\\\\", "\b": "\\b", "\t": "\\t", "\n": "\\n", "\f": "\\f", "\r": "\\r"}


def _toml_str(s: str) -> str:
    out = []
    for c in s:
        if c in _ESCAPES:
            out.append(_ESCAPES[c])
        elif ord(c) < 0x20 or ord(c) == 0x7F:
            out.append(f"\\u{ord(c):04X}")
        else:
            out.append(c)
    return '"' + "".join(out) + '"'


def _toml_key(k: Any) -> str:
    k = str(k)
    return k if _BARE_KEY.fullmatch(k) else _toml_str(k)


def _toml_value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if math.isnan(v):
            return "nan"
        if math.isinf(v):
            return "inf" if v > 0 else "-inf"
        return repr(v)
    if isinstance(v, str):
        return _toml_str(v)
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    if isinstance(v, dict):
        items = ", ".join(f"{_toml_key(k)} = {_toml_value(x)}" for k, x in v.items() if x is not None)
        return "{" + items + "}"
    if isinstance(v, (datetime.date, datetime.time)):
        return v.isoformat()
    raise TypeError(f"cannot write {type(v).__name__} as TOML")


def _is_table_array(v: Any) -> bool:
    return isinstance(v, (list, tuple)) and len(v) > 0 and all(isinstance(x, dict) for x in v)


def _emit(out: list[str], prefix: list[str], table: dict) -> None:
    for k, v in table.items():  # plain values first, they belong to this table
        if v is not None and not isinstance(v, dict) and not _is_table_array(v):
            out.append(f"{_toml_key(k)} = {_toml_value(v)}")
    for k, v in table.items():
        name = ".".join(_toml_key(x) for x in prefix + [k])
        if isinstance(v, dict):
            out += ["", f"[{name}]"]
            _emit(out, prefix + [k], v)
        elif _is_table_array(v):
            for item in v:
                out += ["", f"[[{name}]]"]
                _emit(out, prefix + [k], item)


def dump_toml(d: dict) -> str:
    """TOML text of a nested dict (None values are left out)."""
    out: list[str] = []
    _emit(out, [], d)
    while out and out[0] == "":
        out.pop(0)
    return "\n".join(out) + "\n"


def dump_config(cfg: dict) -> str:
    """TOML text of a resolved config; load_config of it gives cfg back."""
    cfg = copy.deepcopy(cfg)
    # keys the objects / the camera path replace hold their defaults, which
    # may not be given next to them: leave them out
    if cfg["scene"].get("objects"):
        for k in SINGLE_MESH_KEYS:
            node = cfg
            *secs, leaf = k.split(".")
            for sec in secs:
                node = node[sec]
            node.pop(leaf, None)
        if not cfg["scene"]["material"]:
            del cfg["scene"]["material"]
    if cfg["camera"].get("keys"):
        for k in ("eye", "target", "up"):
            cfg["camera"].pop(k, None)
    return "# mannavisa resolved configuration\n" + dump_toml(cfg)


def schema_help() -> str:
    """One line per key (key_items): name = default  # doc [constraint]."""
    lines = []
    for path, key in SCHEMA.items():
        for p, k in key_items(path, key):
            c = getattr(k.check, "text", "") if k.check else ""
            d = ("(required)" if k.default is REQUIRED else "(unset)" if k.default is None
                 else _toml_value(k.default))
            lines.append(f"{p} = {d}  # {k.doc}" + (f" [{c}]" if c else ""))
    return "\n".join(lines)


# --- the schema for people: `mannavisa keys`, docs/config.md --------------------

KIND_NAMES = {"str": "string", "float": "float", "int": "integer", "bool": "boolean",
              "vec3": "3 numbers", "mat4": "4x4 matrix", "table": "table", "tables": "array of tables"}


def key_items(path: str, key: Key):
    """(path, key) of a key and, depth first, of the keys of its table or
    of each entry of its array of tables (KEY.ITEM, KEY[].ITEM)."""
    yield path, key
    for k, sub in (key.items or {}).items():
        yield from key_items(f"{path}{'[]' if key.kind == 'tables' else ''}.{k}", sub)


def key_rows(section: str | None = None) -> list[tuple[str, str, str, str, str]]:
    """(key, type, default, range, meaning) of every schema key (the
    entries of an array of tables as KEY[].ITEM, of a table KEY.ITEM), optionally of one
    section (a ConfigError naming it, with a suggestion, when there is no
    such section)."""
    if section is not None:
        secs = sorted(_sections(SCHEMA))
        if section not in secs and section not in SCHEMA:
            raise ConfigError(f"keys: no section '{section}'" + _suggest(section, secs)
                              + f" (sections: {', '.join(s for s in secs if '.' not in s)})")
    rows = []
    for path, key in SCHEMA.items():
        if section is not None and not (path == section or path.startswith(section + ".")):
            continue
        for p, k in key_items(path, key):
            if k.default_doc:
                d = k.default_doc
            elif k.default is REQUIRED:
                d = "(required)"
            elif k.default is None:
                d = "(unset)"
            else:
                d = _toml_value(k.default)
            rng = getattr(k.check, "text", "") if k.check else ""
            rows.append((p, KIND_NAMES[k.kind] + (" or unset" if k.optional else ""), d, rng, k.doc))
    order: dict[str, list] = {}          # by section, sections in order of first appearance
    for r in rows:
        order.setdefault(r[0].partition("[]")[0].rpartition(".")[0], []).append(r)
    return [r for sec in order.values() for r in sec]


def keys_table(section: str | None = None) -> str:
    """`mannavisa keys`: per section, each key with its default, type and
    range, and its meaning on the next line."""
    out, cur = [], None
    for p, kind, d, rng, doc in key_rows(section):
        sec, _, leaf = p.partition("[]")[0].rpartition(".")
        if sec != cur:
            out += ([""] if out else []) + [f"[{sec}]"]
            cur = sec
        name = p[len(sec) + 1:]
        out.append(f"  {name} = {d}    ({kind}{', ' + rng if rng else ''})")
        out.append(f"      {doc}")
    return "\n".join(out)


def _md(text: str) -> str:
    return text.replace("|", "\\|")


def keys_markdown(section: str | None = None) -> str:
    """The Markdown tables of docs/config.md (one per section)."""
    out, cur = [], None
    for p, kind, d, rng, doc in key_rows(section):
        sec = p.partition("[]")[0].rpartition(".")[0]
        if sec != cur:
            out += ([""] if out else []) + [f"### [{sec}]", "", "| key | type | default | range | meaning |",
                                             "|---|---|---|---|---|"]
            cur = sec
        out.append(f"| `{p}` | {kind} | `{_md(d)}` | {_md(rng)} | {_md(doc)} |")
    return "\n".join(out)
