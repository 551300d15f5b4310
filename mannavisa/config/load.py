"""Loading: TOML text, a file or a dict plus ``--set`` overrides, coerced
and checked against the schema, defaults filled in, the camera fitted to
the scene where asked; every problem one ConfigError naming the file
(or ``--set ...``) and the key."""
from __future__ import annotations

import copy
import difflib
import math
from pathlib import Path
from typing import Any, Iterable

try:
    import tomllib
except ModuleNotFoundError:  # Python < 3.11
    import tomli as tomllib

from manna.objects import object_points
from manna.scene import framed_camera
from mannavisa.errors import ConfigError

from .constraints import BUILTIN_MESHES, REQUIRED, _Bad, _describe, _fmt, _suggest
from .schema import Key, SCHEMA, _sections
from .checks import CHECKS


# --- coercion -----------------------------------------------------------------

def _as_float(v: Any) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise _Bad(f"expected a number, got {_describe(v)}")
    try:
        f = float(v)
    except OverflowError:
        f = math.inf
    if not math.isfinite(f):
        raise _Bad(f"must be a finite number, got {_describe(v)}")
    return f


def _as_vec(v: Any, n: int, what: str) -> list[float]:
    if not isinstance(v, (list, tuple)) or len(v) != n:
        raise _Bad(f"expected {what}, got {_describe(v)}")
    try:
        return [_as_float(x) for x in v]
    except _Bad:
        raise _Bad(f"expected {what}, got {_describe(v)}") from None


def _coerce(key: Key, v: Any, path: str, where: str) -> Any:
    """Type-convert and check one value; raises ConfigError."""
    try:
        if v is None and key.optional:
            return None
        k = key.kind
        if k == "float":
            out = _as_float(v)
        elif k == "int":
            if isinstance(v, bool) or not isinstance(v, int):
                raise _Bad(f"expected an integer, got {_describe(v)}")
            out = v
        elif k == "bool":
            if not isinstance(v, bool):
                raise _Bad(f"expected true or false, got {_describe(v)}")
            out = v
        elif k == "str":
            if not isinstance(v, str):
                raise _Bad(f"expected a string, got {_describe(v)}")
            out = v
        elif k == "vec3":
            out = _as_vec(v, 3, "an array of 3 finite numbers")
        elif k == "mat4":
            what = "a 4x4 matrix (4 arrays of 4 finite numbers, row-major)"
            if isinstance(v, (list, tuple)) and len(v) == 16:
                flat = _as_vec(v, 16, what)
                out = [flat[i:i + 4] for i in range(0, 16, 4)]
            elif isinstance(v, (list, tuple)) and len(v) == 4:
                out = [_as_vec(r, 4, what) for r in v]
            else:
                raise _Bad(f"expected {what}, got {_describe(v)}")
        elif k == "tables":
            if not isinstance(v, (list, tuple)):
                raise _Bad(f"expected an array of tables ([[{path}]]), got {_describe(v)}")
            if key.check is not None and (msg := key.check(v)):
                raise _Bad(msg)
            return [_table_item(key.items or {}, x, f"{path}[{i}]", where) for i, x in enumerate(v)]
        elif k == "table":
            return _table_item(key.items or {}, v, path, where)
        else:
            raise AssertionError(f"bad schema kind {k!r} for {path}")
        if key.check is not None and (msg := key.check(out)):
            raise _Bad(msg)
        return out
    except _Bad as e:
        raise _err(f"{where}: {path}: {e}") from None


def _table_item(schema: dict[str, Key], item: Any, path: str, where: str) -> dict:
    if not isinstance(item, dict):
        raise _err(f"{where}: {path}: expected a table, got {_describe(item)}")
    for k in item:
        if k not in schema:
            raise _err(f"{where}: unknown key '{path}.{k}'" + _suggest(str(k), schema))
    out = {}
    for k, key in schema.items():
        if k in item:
            out[k] = _coerce(key, item[k], f"{path}.{k}", where)
        elif key.default is REQUIRED:
            raise _err(f"{where}: {path}: missing required key '{k}'")
        else:
            out[k] = copy.deepcopy(key.default)
    return out


def _err(msg: str) -> ConfigError:
    """A ConfigError whose message is guaranteed to be one printable line."""
    return ConfigError("".join(c if c.isprintable() else repr(c)[1:-1] for c in msg))


# --- building -----------------------------------------------------------------

def _unknown(where: str, path: str) -> ConfigError:
    """Unknown key: suggest a real key of the same section (compared by
    the name inside the section), at top level a section, or nothing."""
    sec, _, leaf = path.rpartition(".")
    secs = _sections(SCHEMA)
    if sec and sec not in secs:          # a misspelt section: the key in the section meant
        m = difflib.get_close_matches(sec, sorted(secs), n=1, cutoff=0.6)
        fixed = f"{m[0]}.{leaf}" if m else ""
        hint = f"; did you mean '{fixed}'?" if fixed in SCHEMA or fixed in secs else ""
    elif sec:
        inside = {p[len(sec) + 1:]: p for p in list(SCHEMA) + sorted(secs)
                  if p.startswith(sec + ".")}
        m = difflib.get_close_matches(leaf, list(inside), n=1, cutoff=0.6)
        hint = f"; did you mean '{inside[m[0]]}'?" if m else ""
    else:
        hint = _suggest(path, sorted(s for s in _sections(SCHEMA) if "." not in s)
                        + [p for p in SCHEMA if "." not in p])
    return _err(f"{where}: unknown key '{path}'" + hint)


def _flatten(raw: dict, where: str, flat: dict, prefix: str = "") -> None:
    sections = _sections(SCHEMA)
    for k, v in raw.items():
        path = f"{prefix}{k}"
        if path in SCHEMA:
            flat[path] = (v, where)
        elif path in sections:
            if not isinstance(v, dict):
                raise _err(f"{where}: {path}: expected a table, got {_describe(v)}")
            _flatten(v, where, flat, path + ".")
        else:
            raise _unknown(where, path)


def _parse_override(arg: str) -> tuple[str, Any, str]:
    where = f"--set {arg}"
    key, sep, text = arg.partition("=")
    key, text = key.strip(), text.strip()
    if not sep or "." not in key or not all(key.split(".")):
        raise _err(f"{where}: expected section.key=value")
    if key not in SCHEMA:
        raise _unknown(where, key)
    try:
        doc = tomllib.loads(f"v = {text}\n")
        value = doc["v"] if list(doc) == ["v"] else text
    except (ValueError, RecursionError):  # TOMLDecodeError is a ValueError
        value = text
    if SCHEMA[key].kind == "str" and not isinstance(value, str):
        value = text  # e.g. --set scene.mesh=true keeps the text
    return key, value, where


def _resolve_mesh(mesh: str, base_dir: Path | None, from_cli: bool) -> tuple[str | None, list[Path]]:
    """(the mesh file's path, or None when it is in none of the places
    looked in; those places)."""
    if mesh in BUILTIN_MESHES:
        return mesh, []
    p = Path(mesh)
    if p.is_absolute():
        return (mesh if p.exists() else None), [p.parent]
    # --set paths are relative to the CWD first; file paths to the file's dir
    looked = [Path.cwd()]
    if base_dir is not None:
        looked = looked + [base_dir] if from_cli else [base_dir] + looked
    for d in looked:
        if (d / p).exists():
            return (mesh if d == Path.cwd() else str(d / p)), looked
    return None, looked


def _places(dirs: list[Path]) -> str:
    names = []
    for d in dirs:
        a = d.resolve()
        names.append(f"{a}/" + (" (the current directory)" if a == Path.cwd().resolve() else ""))
    return " and ".join(dict.fromkeys(names))


def _build(raw: dict, source: str, overrides: Iterable[str] | None,
           base_dir: Path | None, notes: list | None = None) -> dict:
    flat: dict[str, tuple[Any, str]] = {}
    if not isinstance(raw, dict):
        raise _err(f"{source}: expected a table at top level, got {_describe(raw)}")
    _flatten(raw, source, flat)
    for arg in overrides or ():
        key, value, where = _parse_override(str(arg))
        flat[key] = (value, where)

    cfg: dict[str, Any] = {}
    for path, key in SCHEMA.items():
        if path in flat:
            value, where = flat[path]
            out = _coerce(key, value, path, where)
        elif key.default is REQUIRED:
            raise _err(f"{source}: missing required key '{path}'")
        else:
            out = copy.deepcopy(key.default)
        node = cfg
        *secs, leaf = path.split(".")
        for s in secs:
            node = node.setdefault(s, {})
        node[leaf] = out

    scene = cfg["scene"]
    h = scene["hue"] % 360.0
    scene["hue"] = 0.0 if h >= 360.0 else h  # (-tiny) % 360 rounds to 360
    if "scene.mesh" in flat:
        where = flat["scene.mesh"][1]
        found, looked = _resolve_mesh(scene["mesh"], base_dir, where.startswith("--set "))
        if found is None:
            raise _err(f"{where}: scene.mesh: no mesh file {_fmt(scene['mesh'])} "
                       f"(looked in {_places(looked)})")
        scene["mesh"] = found
    if "scene.objects" in flat:
        where = flat["scene.objects"][1]
        for i, o in enumerate(scene["objects"]):
            h = o["hue"] % 360.0
            o["hue"] = 0.0 if h >= 360.0 else h
            found, looked = _resolve_mesh(o["mesh"], base_dir, where.startswith("--set "))
            if found is None:
                raise _err(f"{where}: scene.objects[{i}].mesh: no mesh file {_fmt(o['mesh'])} "
                           f"(looked in {_places(looked)})")
            o["mesh"] = found
    for i, o in enumerate(scene["objects"] or [scene]):
        for k in ("texture", "bump"):
            if o.get(k) and o[k] != "checker":
                key = f"scene.objects[{i}].{k}" if scene["objects"] else f"scene.{k}"
                src = flat.get("scene.objects" if scene["objects"] else f"scene.{k}", (None, source))[1]
                found, looked = _resolve_mesh(o[k], base_dir, src.startswith("--set "))
                if found is None:
                    raise _err(f"{src}: {key}: no texture file {_fmt(o[k])} (looked in {_places(looked)})")
                o[k] = found

    explicit = set(flat)
    for check in CHECKS:
        bad = check(cfg, explicit)
        if bad:
            keys, msg = bad
            where = next((flat[k][1] for k in keys if k in flat), source)
            raise _err(f"{where}: {msg}")
    bad = _fit_camera(cfg, explicit, notes, {k for k, (_v, w) in flat.items() if w.startswith("--set ")})
    if bad:
        keys, msg = bad
        where = next((flat[k][1] for k in keys if k in flat), source)
        raise _err(f"{where}: {msg}")
    meshes = [o["mesh"] for o in scene["objects"]] or [scene["mesh"]]
    if "scene.polygon_pixels" in explicit and not set(meshes) & set(BUILTIN_MESHES) and notes is not None:
        notes.append("scene.polygon_pixels is ignored: it sizes the triangles of built-in scenes only, "
                     + (f"and scene.mesh is a file ({Path(scene['mesh']).name})" if not scene["objects"]
                        else "and every object's mesh is a file"))
    return cfg


def _fit_camera(cfg: dict, explicit: set[str], notes: list | None, cli: set[str] = frozenset()):
    """camera.fit: "auto" unless the config gives camera.eye.  Auto frames
    the scene (manna.scene.framed_camera) and leaves fit = "off" with the
    camera it chose, so the resolved config reproduces the frames.  It fits
    near and far, and the stereo convergence and eye separation, too, unless
    --set gives them (cli: the keys --set gave): a file's were chosen for
    its own camera, and kept they would cut away, or look past, the scene
    the fit framed."""
    cam = cfg["camera"]
    if "camera.fit" not in explicit:
        cam["fit"] = "off" if ("camera.eye" in explicit or cam["keys"]) else "auto"
    if cam["fit"] != "auto":
        return None
    cam["fit"] = "off"
    if cam["keys"]:                  # the path gives every frame's camera
        if notes is not None:
            notes.append("camera.fit = auto is ignored: camera.keys gives the camera of every frame")
        return None
    objs = cfg["scene"]["objects"]
    fc = framed_camera(cfg, points=object_points(cfg) if objs else None)
    if fc is None:
        if notes is not None:
            notes.append("camera.fit = auto: nothing to frame (no triangles, or all in one "
                         "spot): the camera as given")
        return None
    cam["eye"], cam["target"] = fc["eye"], fc["target"]
    for k in ("near", "far"):
        if f"camera.{k}" not in cli:
            cam[k] = fc[k]
    if not cam["far"] > cam["near"]:
        return (("camera.near", "camera.far"),
                f"camera.near: must be less than camera.far ({_fmt(cam['far'])}) of the framed "
                f"scene, got {_fmt(cam['near'])}")
    st = cfg["stereo"]
    conv0 = SCHEMA["stereo.convergence"].default
    if "stereo.convergence" not in cli:
        st["convergence"] = fc["distance"]
    if "stereo.eye_separation" not in cli:   # the default ratio to the default distance
        st["eye_separation"] = SCHEMA["stereo.eye_separation"].default * fc["distance"] / conv0
    if notes is not None:
        v = ", ".join(f"{x:.4g}" for x in cam["eye"])
        t = ", ".join(f"{x:.4g}" for x in cam["target"])
        pinned = [k for k in ("camera.near", "camera.far", "stereo.convergence", "stereo.eye_separation")
                  if k in cli]
        notes.append(f"camera framed (camera.fit = auto): eye [{v}], target [{t}], "
                     f"near {cam['near']:.4g}, far {cam['far']:.4g}"
                     + (f" ({' and '.join(pinned)} as --set gives)" if pinned else ""))
    return None


def config_from_text(text: str, source: str = "<text>", overrides: Iterable[str] = (),
                     base_dir: str | Path | None = None, notes: list | None = None) -> dict:
    """Parse TOML text and build a config (``source`` names it in errors;
    ``notes`` collects one-line remarks for the user: the framed camera, a
    key that does not apply)."""
    try:
        raw = tomllib.loads(text)
    except (ValueError, RecursionError) as e:  # TOMLDecodeError is a ValueError
        raise _err(f"{source}: TOML syntax error: {' '.join(str(e).split())}") from None
    return _build(raw, source, overrides, Path(base_dir) if base_dir is not None else None, notes)


def config_from_dict(d: dict, source: str = "<dict>", overrides: Iterable[str] = ()) -> dict:
    """Build a config from an already-parsed nested dict (for tests)."""
    return _build(d, source, overrides, None)


def load_config(path: str | Path | None, overrides: Iterable[str] = (), notes: list | None = None) -> dict:
    """Read a TOML config file (None: defaults), apply overrides, validate,
    frame the camera (camera.fit); notes: see config_from_text."""
    if path is None:
        return _build({}, "<defaults>", overrides, None, notes)
    src = str(path)
    p = Path(path)
    try:
        data = p.read_bytes()
    except FileNotFoundError:
        raise _err(f"{src}: no such file") from None
    except IsADirectoryError:
        raise _err(f"{src}: is a directory, not a config file") from None
    except OSError as e:
        raise _err(f"{src}: cannot read ({e.strerror or e})") from None
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as e:
        raise _err(f"{src}: not UTF-8 text (bad byte at offset {e.start})") from None
    return config_from_text(text, src, overrides, p.parent, notes)


def defaults() -> dict:
    """The default configuration."""
    return load_config(None)


