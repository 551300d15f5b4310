"""Run configuration: a TOML file plus ``--set section.key=value`` overrides.

``load_config(path, overrides)`` validates against ``SCHEMA``, fills in
defaults and returns a plain nested dict (``cfg["camera"]["fov_y"]``).
``dump_config(cfg)`` writes it back as TOML.  Every problem raises a
one-line ``ConfigError`` naming the file (or ``--set ...``) and the key.

To add a key: add one line to ``SCHEMA`` (schema.py).  Checks spanning
several keys go in ``CHECKS`` (checks.py).  The package: constraints.py
(value checks), schema.py (Key, Prov, SCHEMA, FIXED), checks.py,
load.py (coercion, building, camera fitting, load_config) and text.py
(TOML out, the key tables).
"""
from .checks import CHECKS, TILE_GRID, decomposition_layout
from .constraints import BUILTIN_MESHES, REQUIRED
from .load import config_from_dict, config_from_text, defaults, load_config
from .schema import FIXED, LIGHT_SCHEMA, PROVENANCES, SCHEMA, SHADINGS, Key, Prov, model_constants
from .text import dump_config, dump_toml, key_rows, keys_markdown, keys_table, schema_help

__all__ = [
    "SCHEMA", "LIGHT_SCHEMA", "CHECKS", "Key", "Prov", "FIXED", "REQUIRED", "BUILTIN_MESHES",
    "PROVENANCES", "SHADINGS", "TILE_GRID", "decomposition_layout", "model_constants",
    "load_config", "config_from_text", "config_from_dict", "dump_config",
    "dump_toml", "defaults", "schema_help", "key_rows", "keys_table", "keys_markdown",
]
