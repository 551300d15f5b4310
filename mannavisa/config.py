"""Run configuration: a TOML file plus ``--set section.key=value`` overrides.

``load_config(path, overrides)`` validates against ``SCHEMA``, fills in
defaults and returns a plain nested dict (``cfg["camera"]["fov_y"]``).
``dump_config(cfg)`` writes it back as TOML.  Every problem raises a
one-line ``ConfigError`` naming the file (or ``--set ...``) and the key.

To add a key: add one line to ``SCHEMA``.  Checks spanning several keys
go in ``CHECKS``.
"""
from __future__ import annotations

import copy
import datetime
import difflib
import math
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Iterable

try:
    import tomllib
except ModuleNotFoundError:  # Python < 3.11
    import tomli as tomllib

import numpy as np

from manna import camerapath
from manna.node import RM_HEADER, RM_WORD
from manna.objects import object_points
from manna.scene import framed_camera
from mannavisa.errors import ConfigError
from network.model.topology import PAPER_PORTS
from visa import fixedpoint as fx
from visa import shading
from visa.framebuffer import BANKS
from visa.renderer import RM_SLOTS
from visa.errors import TextureError
from visa.texture import TextureMemory, height_of, image_of

__all__ = [
    "SCHEMA", "LIGHT_SCHEMA", "CHECKS", "Key", "Prov", "FIXED", "REQUIRED", "BUILTIN_MESHES",
    "model_constants",
    "load_config", "config_from_text", "config_from_dict", "dump_config",
    "dump_toml", "defaults", "schema_help",
]


class _Required:
    def __repr__(self) -> str:
        return "REQUIRED"


REQUIRED: Any = _Required()  # default of a key that must be given


class _Bad(Exception):
    """A value fails its key's type or constraint (message without key)."""


# --- constraints: check(value) -> error text or None; .text for help -------

def _fmt(v: Any) -> str:
    """Short one-line rendering of a value for messages."""
    if isinstance(v, bool):
        s = "true" if v else "false"
    elif isinstance(v, int):
        s = str(v) if v.bit_length() < 256 else f"<{v.bit_length()}-bit integer>"
    elif isinstance(v, float):
        s = repr(v)
    elif isinstance(v, str):
        s = repr(v)
    elif isinstance(v, (list, tuple)):
        s = "[" + ", ".join(_fmt(x) for x in v[:17]) + (", ...]" if len(v) > 17 else "]")
    elif isinstance(v, dict):
        s = "{" + ", ".join(f"{k} = {_fmt(x)}" for k, x in list(v.items())[:8]) + "}"
    elif v is None:
        s = "None"
    else:
        s = str(v)
    return s if len(s) <= 80 else s[:77] + "..."


def _describe(v: Any) -> str:
    """'string 'abc'', 'boolean true', ... for type errors."""
    if isinstance(v, bool):
        kind = "boolean"
    elif isinstance(v, int):
        kind = "integer"
    elif isinstance(v, float):
        kind = "float"
    elif isinstance(v, str):
        kind = "string"
    elif isinstance(v, (list, tuple)):
        kind = "array"
    elif isinstance(v, dict):
        kind = "table"
    elif isinstance(v, (datetime.date, datetime.time)):
        kind = "date/time"
    elif v is None:
        return "nothing (None)"
    else:
        kind = type(v).__name__
    return f"{kind} {_fmt(v)}"


def _check(ok: Callable[[Any], bool], text: str) -> Callable[[Any], str | None]:
    def check(v: Any) -> str | None:
        return None if ok(v) else f"{text}, got {_fmt(v)}"
    check.text = text  # type: ignore[attr-defined]
    return check


def between(lo, hi):
    return _check(lambda v: lo <= v <= hi, f"must be between {lo} and {hi}")


def strictly_between(lo, hi):
    return _check(lambda v: lo < v < hi, f"must be strictly between {lo} and {hi}")


def ge_lt(lo, hi):
    return _check(lambda v: lo <= v < hi, f"must be >= {lo} and < {hi}")


def gt(lo):
    return _check(lambda v: v > lo, f"must be > {lo}")


def ge(lo):
    return _check(lambda v: v >= lo, f"must be >= {lo}")


def each(inner):
    """Apply a scalar constraint to every component of a vector."""
    return _check(lambda v: all(inner(x) is None for x in v),
                  "each component " + inner.text)


nonzero = _check(lambda v: any(x != 0.0 for x in v), "must not be the zero vector")


def _suggest(word: str, choices: Iterable[str]) -> str:
    m = difflib.get_close_matches(word, list(choices), n=1, cutoff=0.6)
    return f"; did you mean '{m[0]}'?" if m else ""


def one_of(*choices: str):
    def check(v: str) -> str | None:
        if v in choices:
            return None
        return f"must be one of {', '.join(choices)}, got {_fmt(v)}" + _suggest(v, choices)
    check.text = "one of " + "|".join(choices)  # type: ignore[attr-defined]
    return check


def one_of_int(*choices: int):
    def check(v: int) -> str | None:
        return None if v in choices else f"must be one of {', '.join(map(str, choices))}, got {_fmt(v)}"
    check.text = "one of " + "|".join(map(str, choices))  # type: ignore[attr-defined]
    return check


def at_most(n: int):
    def check(v: list) -> str | None:
        return None if len(v) <= n else f"at most {n} entries allowed, got {len(v)}"
    check.text = f"at most {n} entries"  # type: ignore[attr-defined]
    return check


BUILTIN_MESHES = ("sphere", "torus", "spheres")
MESH_SUFFIXES = (".obj", ".ply")


def _mesh_check(v: str) -> str | None:
    if v in BUILTIN_MESHES or Path(v).suffix.lower() in MESH_SUFFIXES:
        return None
    return (f"must be one of {', '.join(BUILTIN_MESHES)} or a .obj/.ply path, "
            f"got {_fmt(v)}" + _suggest(v, BUILTIN_MESHES))


_mesh_check.text = "sphere|torus|spheres or a .obj/.ply path"  # type: ignore[attr-defined]


# --- the schema --------------------------------------------------------------

PROVENANCES = ("paper", "derived", "assumed")


@dataclass(frozen=True)
class Prov:
    """Where a model constant's value comes from (docs/models.md, `mannavisa
    study constants`).  kind: "paper" (stated; source gives the section),
    "derived" (source: from which paper figure, by which arithmetic) or
    "assumed" (source: the reason; lo..hi the plausible range the
    sensitivity study and the paper table's bands sweep).  timing: the
    constant enters a virtual-time figure (False: pixels only)."""
    kind: str
    source: str
    unit: str = ""
    group: str = ""
    lo: Any = None
    hi: Any = None
    timing: bool = True
    shown: str | None = None     # the value as the table shows it, if not the number
    applies: tuple = ()          # ((key, value), ...): a what-if's constant enters only then
    # an assumed constant's prior over lo..hi (studies.bands.Constant.sample):
    # "uniform", "log-uniform", "triangular" / "log-triangular" (peak at mode,
    # the stated guess) or "levels" (levels: ((value, weight), ...)); an int
    # key's integers each weigh the prior's mass within +-0.5 of them
    prior: str = "uniform"
    mode: Any = None
    levels: tuple = ()
    prior_why: str = ""


@dataclass(frozen=True)
class Key:
    """One config key.  kind: str|float|int|bool|vec3|mat4|table|tables.
    prov: a model constant's provenance (None: not a model constant)."""
    kind: str
    default: Any
    check: Callable[[Any], str | None] | None = None
    doc: str = ""
    optional: bool = False       # None allowed (means "not set")
    items: dict | None = None    # kind "table": its schema; "tables": schema of each entry
    prov: Prov | None = None
    default_doc: str = ""        # how the default is chosen, when it is not one value


LIGHT_SCHEMA: dict[str, Key] = {
    "direction": Key("vec3", REQUIRED, nonzero, "direction towards the light (world)"),
    "color": Key("vec3", [1.0, 1.0, 1.0], each(ge(0)), "light colour (RGB)"),
}

#: the lighting model's coefficients (manna.reflectance): [scene.material]
#: and each object's material table
MATERIAL_SCHEMA: dict[str, Key] = {
    "ka": Key("float", 0.1, between(0, 1), "ambient coefficient"),
    "kd": Key("float", 0.7, between(0, 1), "diffuse coefficient"),
    "ks": Key("float", 0.5, between(0, 1), "specular coefficient"),
    "shininess": Key("float", 32.0, ge(0), "specular exponent"),
}

#: an object's texture and bump map (visa.texture): per object and for the [scene] mesh
def _png_check(v: str) -> str | None:
    if v == "checker" or Path(v).suffix.lower() == ".png":
        return None
    return f'must be "checker" or a .png path, got {_fmt(v)}'


_png_check.text = 'checker or a .png path'  # type: ignore[attr-defined]


def _bump_check(v: str) -> str | None:
    return None if Path(v).suffix.lower() == ".png" else f"must be a .png path (a height map), got {_fmt(v)}"


_bump_check.text = "a .png path"  # type: ignore[attr-defined]

TEXTURE_SCHEMA: dict[str, Key] = {
    "texture": Key("str", None, _png_check, 'texture: "checker" (built in, 64x64) or a .png path; its '
                   "texel RGB multiplies the shaded RGB (OpenGL modulate); the mesh needs texture "
                   "coordinates (OBJ vt, PLY u v / s t)", optional=True),
    "bump": Key("str", None, _bump_check, "height map (.png, its luminance) for bump mapping through the "
                "reflectance map (visa.shading = reflectance-map)", optional=True),
    "bump_scale": Key("float", 1.0, between(0, 1000), "bump: normal tilt in radians per unit height "
                      "difference per texel"),
    "texture_wrap": Key("str", "repeat", one_of("repeat", "clamp"), "texture coordinates outside [0, 1]"),
    "texture_filter": Key("str", "nearest", one_of("nearest", "bilinear"),
                          "texel filter: nearest (1 fetch per pixel) or bilinear (4)"),
}

#: one keyframe of an object's transform ([[scene.objects.keys]])
OBJECT_KEY_SCHEMA: dict[str, Key] = {
    "frame": Key("int", REQUIRED, between(0, 100_000), "frame of the key (strictly increasing)"),
    "transform": Key("mat4", REQUIRED, None, "model matrix at that frame, 4x4 row-major"),
}

#: one object of [[scene.objects]] (manna.objects)
OBJECT_SCHEMA: dict[str, Key] = {
    "mesh": Key("str", REQUIRED, _mesh_check, "built-in mesh or .obj/.ply path"),
    "transform": Key("mat4", None, None, "model matrix, 4x4 row-major (before the keys)", optional=True),
    "hue": Key("float", 30.0, None, "object hue, degrees (mod 360)"),
    "saturation": Key("float", 0.8, between(0, 1), "object colour saturation"),
    "material": Key("table", {k: v.default for k, v in MATERIAL_SCHEMA.items()}, None,
                    "the object's material (ka, kd, ks, shininess)", items=MATERIAL_SCHEMA),
    "transparency": Key("float", 0.0, between(0, 1), "0 opaque .. 1 invisible (screen door, visa.screendoor)"),
    "spin_deg_per_frame": Key("float", 0.0, None, "rotation in place per frame, degrees"),
    "spin_axis": Key("vec3", [0.0, 1.0, 0.0], nonzero, "spin axis (world), through the object's origin"),
    "keys": Key("tables", [], at_most(10_000), "keyframed transforms ([[scene.objects.keys]])",
                items=OBJECT_KEY_SCHEMA),
    "lights": Key("tables", None, at_most(8), "the object's own lights (default: scene.lights)",
                  optional=True, items=LIGHT_SCHEMA),
    **TEXTURE_SCHEMA,
}

#: one key of the camera path ([[camera.keys]], manna.camerapath)
CAMERA_KEY_SCHEMA: dict[str, Key] = {
    "frame": Key("int", REQUIRED, between(0, 100_000), "frame of the key (strictly increasing)"),
    "eye": Key("vec3", REQUIRED, None, "eye position at that frame"),
    "target": Key("vec3", REQUIRED, None, "point looked at"),
    "up": Key("vec3", [0.0, 1.0, 0.0], nonzero, "up vector"),
}

SHADINGS = shading.NAMES


def _i860(work: str, lo: float, hi: float, applies: tuple = ()) -> "Prov":
    """An i860 cycle estimate (manna/costmodel.py) and its range."""
    return Prov("assumed", work + "; no cycle counts in the paper (estimated at about one flop "
                "per cycle); lo x0.5: the i860's dual-operation mode (an add and a multiply per "
                "cycle), hi x2: compiled code's loads, stores and pipeline stalls",
                "cycles", "MANNA", lo=lo, hi=hi, applies=applies, prior="log-triangular",
                mode=(lo * hi) ** 0.5, prior_why="peaks at the estimate, symmetric in ratio: x0.5 as "
                "likely as x2")

SCHEMA: dict[str, Key] = {
    "scene.mesh": Key("str", "sphere", _mesh_check, "built-in mesh or .obj/.ply path (a relative path: next to the config file, then in the current directory)"),
    "scene.hue": Key("float", 30.0, None, "object hue, degrees (mod 360)"),
    "scene.saturation": Key("float", 0.8, between(0, 1), "object colour saturation"),
    "scene.transform": Key("mat4", None, None, "model matrix, 4x4 row-major", optional=True),
    "scene.spin_deg_per_frame": Key("float", 0.0, None, "rotation per frame about camera.up through the origin, degrees"),
    **{f"scene.{k}": v for k, v in TEXTURE_SCHEMA.items()},
    "scene.polygon_pixels": Key("float", 15.0, gt(0), "mean on-screen polygon size, pixels: sizes the triangles of a built-in scene (ignored for a .obj/.ply mesh)"),
    **{f"scene.material.{k}": v for k, v in MATERIAL_SCHEMA.items()},
    "scene.lights": Key("tables", [{"direction": [1.0, 1.0, 1.0], "color": [1.0, 1.0, 1.0]}],
                        at_most(8), "directional lights ([[scene.lights]]; [] = ambient only)",
                        items=LIGHT_SCHEMA),
    "scene.objects": Key("tables", [], at_most(256),
                         "objects ([[scene.objects]]); when given, replace scene.mesh and its keys",
                         items=OBJECT_SCHEMA),
    "camera.fit": Key("str", "auto", one_of("auto", "off"), "auto: frame the scene's bounds along the view direction target - eye; off: the camera as given",
                      default_doc='"auto", or "off" when camera.eye or camera.keys is given'),
    "camera.eye": Key("vec3", [0.0, 0.0, 3.0], None, "eye position (with fit = auto: only the view direction counts)"),
    "camera.target": Key("vec3", [0.0, 0.0, 0.0], None, "point looked at (with fit = auto: only the view direction counts)"),
    "camera.up": Key("vec3", [0.0, 1.0, 0.0], nonzero, "up vector"),
    "camera.fov_y": Key("float", 45.0, strictly_between(0, 180), "vertical field of view, degrees"),
    "camera.near": Key("float", 0.1, gt(0), "near plane distance"),
    "camera.far": Key("float", 100.0, gt(0), "far plane distance (> near)"),
    "camera.keys": Key("tables", [], at_most(10_000),
                       "camera path ([[camera.keys]]): frame, eye, target, up; replaces eye/target/up",
                       items=CAMERA_KEY_SCHEMA),
    "display.width": Key("int", 1280, between(1, 8192), "frame width, pixels"),
    "display.height": Key("int", 1024, between(1, 8192), "frame height, pixels"),
    "display.background": Key("vec3", [0.0, 0.0, 0.0], each(between(0, 1)), "background RGB"),
    "visa.shading": Key("str", "reflectance-map", one_of(*SHADINGS), "shading method"),
    "visa.rm_size": Key("int", 180, between(45, 720), "reflectance map size (entries per axis)",
                        prov=Prov("paper", "sec. 4: '180 by 180 = 32400 RM-entries'", "entries/axis",
                                  "shader")),
    "visa.atan_bits": Key("int", 10, between(4, 16), "mantissa bits of the arctan table address",
                          prov=Prov("assumed", "the arctan tables' address width is not given (Figure 6 "
                                    "labels 16-bit paths); 10 bits resolve the 180 cells' boundaries "
                                    "(docs/accuracy.md); lo 8 / hi 12: a 256- to 4096-word table per "
                                    "exponent.  Pixels only, no time: study accuracy covers it",
                                    "bits", "shader", lo=8, hi=12, timing=False,
                                    prior_why="uniform: each width 8..12 equally weighted")),
    "visa.local_viewer": Key("bool", True, None, "phong/gouraud: per-pixel view vector (false: viewer at infinity)"),
    "visa.rm_lazy": Key("bool", False, None, "render: compute only the RM cells the frame's triangles can address"),
    "visa.bank_sequence": Key("str", "even-odd", one_of("even-odd", "plain"), "frame buffer bank order",
                              prov=Prov("paper", "sec. 6, Figure 10b: even lines A..H, odd lines E F G H A B C D",
                                        "", "frame buffer")),
    "visa.bank_fifo": Key("int", 2, between(1, 64), "writes each frame-buffer bank controller holds (in service + queued)",
                          prov=Prov("assumed", "sec. 6 names 'individual bank controllers', not their depth.  "
                                    "2: the write in service plus one latched (address, data), the least "
                                    "that frees the image bus while a bank completes its 200 ns cycle; the "
                                    "paper adds the even/odd sequence to raise the write rate, which pays "
                                    "only while controller queues are short.  lo 1: no latch; hi 8: a small "
                                    "FIFO per controller", "writes", "frame buffer", lo=1, hi=8, prior="triangular", mode=2,
                                    prior_why="peaks at the stated guess 2 (the least that frees the bus); a small FIFO per controller is possible, so the prior falls linearly to 8")),
    "visa.fcm_bits": Key("int", 8, between(1, 16), "frame counter memory bits per pixel (sec. 5)",
                         prov=Prov("paper", "sec. 5: 'a 8-bit frame counter memory (FCM)'", "bits", "Z-filter")),
    "visa.texture_interp": Key("str", "perspective", one_of("perspective", "affine"),
                               "texture coordinates: perspective-correct (a divide per pixel) or affine "
                               "(cheaper, wrong under perspective)"),
    "visa.texture_banks": Key("int", 4, one_of_int(1, 2, 4), "texture memory banks (texel column/row "
                              "parity interleave; a bilinear 2x2 footprint hits 4 banks once)"),
    "visa.t_texel": Key("float", 20e-9, ge(0), "texture memory read, s per fetch and bank (a pixel whose "
                        "fetches take longer than visa.t_pixel stalls the pipeline)"),
    "visa.texture_memory_kb": Key("int", 4096, between(1, 1 << 20), "texture memory, KiB (32-bit texels)"),
    "visa.t_pixel": Key("float", 20e-9, ge(0), "pipeline clock per pixel, s (50 MHz; FCM init of 1/255 of 1280x1024 in ~0.1 ms, sec. 5)",
                        prov=Prov("derived", "sec. 5: the FCM segment (1/255 of 1280 x 1024 = 5,140 entries) "
                                  "is initialised in '0.1 ms', one entry per clock: 0.1 ms / 5,140 = "
                                  "19.5 ns, a 20 ns (50 MHz) clock for the PCC, the SI and the RGB "
                                  "pipeline (one pixel per clock); RM words load at the same rate",
                                  "s", "rendering processor")),
    "visa.t_fb_write": Key("float", 25e-9, gt(0), "image-bus write displacement, s (40 M pixels/s, sec. 6); banks busy 8x this",
                           prov=Prov("paper", "sec. 6: 'With an access time-displacement of 25ns a maximum "
                                     "write-input bandwidth of 40 Mpixel/sec'", "s", "frame buffer")),
    "visa.t_scanline": Key("float", 0.0, ge(0), "PCC: time to take the next span from the SI FIFO, s",
                           prov=Prov("assumed", "the PCC loads the next span's x and z from the FIFO while it "
                                     "issues the last pixel of the current one (the span's end, x = x_r - 1, "
                                     "is known a clock ahead): 0.  hi: one clock per span",
                                     "s", "rendering processor", lo=0.0, hi=20e-9, prior="triangular", mode=0.0,
                                     prior_why="peaks at the guess 0 (the span end is known a clock ahead); a whole clock per span is the worst case")),
    "visa.t_triangle": Key("float", 20e-9, ge(0), "SI: swap of the double-buffered initialising registers per parameter set, s",
                           prov=Prov("assumed", "sec. 3: each polygon's parameter set is loaded into the "
                                     "pipelines' initialising registers.  The FIFO of sec. 3.2 balances the "
                                     "load across polygons only if the SI can start the next polygon while "
                                     "the PCC still works on this one, i.e. the registers are double "
                                     "buffered: one clock (the swap).  hi 6 clocks: the six words the SI "
                                     "reads (x_l, x_r, two edge slopes, z, dz/dy) copied over one bus",
                                     "s", "rendering processor", lo=20e-9, hi=120e-9, prior="triangular", mode=20e-9,
                                     prior_why="peaks at the guess, one clock (the double-buffered swap the FIFO needs); six clocks, the copy over one bus, is the worst case")),
    "visa.si_clocks_per_scanline": Key("int", 4, between(0, 64), "SI: pipeline clocks per scanline (Algorithm 1's four steps, sec. 3.2)",
                                       prov=Prov("assumed", "sec. 3.2: 'Four computation steps, illustrated by "
                                                 "algorithm 1, are required'.  Step 4 steps the edges for the "
                                                 "next scanline (drawn as its initialisation), so that "
                                                 "scanline's step 1 waits for it, and Algorithm 2 runs the "
                                                 "normal initializer in lock step with a NOOP step: one step "
                                                 "per clock, scanlines not overlapped, 4.  lo 1: steps 1-3 "
                                                 "pipelined behind the one-add edge recurrence",
                                                 "clocks", "rendering processor", lo=1, hi=4, prior="triangular", mode=4,
                                                 prior_why="peaks at the paper's four steps, one per clock; overlapping them is a design the paper does not describe, so fewer clocks weigh less")),
    "visa.si_fifo_depth": Key("int", 16, between(1, 4096), "spans the SI -> PCC FIFO holds (sec. 3.2)",
                              prov=Prov("assumed", "sec. 3.2: 'To achieve a sufficient load balance between "
                                        "the SI and the PCC units a FIFO-buffer is used'; no depth.  Balancing "
                                        "short against long spans needs the spans of a few polygons (a "
                                        "15-pixel triangle has about 6 scanlines): 16 entries, a 16-word FIFO "
                                        "part or register file.  lo 2: the least that buffers beyond the "
                                        "PCC's input register; hi 256: a 256-word FIFO chip",
                                        "spans", "rendering processor", lo=2, hi=256, prior="log-uniform",
                                        prior_why="no depth the paper supports over two orders of magnitude of FIFO parts: every factor of two equally likely")),
    "visa.t_zcompare": Key("float", 20e-9, ge(0), "Z-filter: extra time of a pixel that needs the z-memory comparison (FCM == FC), s",
                           prov=Prov("assumed", "sec. 5: where FCM != FC 'the z-value comparison can be "
                                     "substituted by a much faster comparison of the FC-state with the "
                                     "FCM-entries', z is written directly; FCM == FC needs the z-memory read "
                                     "and the 24-bit comparison before the write, one more memory cycle: "
                                     "a clock.  lo 0: read-modify-write within the clock.  The paper's rows "
                                     "do not depend on it: on the convex sphere no pixel is drawn twice "
                                     "(0 comparisons)", "s", "Z-filter", lo=0.0, hi=20e-9,
                                     prior_why="uniform: neither design is the likelier one")),
    "visa.rgb_stages": Key("int", 20, between(0, 256), "RGB pipeline stages (Figure 2): drained once per frame",
                           prov=Prov("paper", "Figure 2: the RGB pipeline's '20 stages'.  No fill per polygon: "
                                     "the FIFO lets scanlines of consecutive polygons follow each other, so "
                                     "a polygon's values (hue, saturation, RM, mode) travel with its pixels "
                                     "and the pipeline never drains between polygons; it drains once per "
                                     "frame, before the Z-filter beside its last stage is done: 20 clocks = "
                                     "400 ns, charged (2.4e-5 of a 17 ms frame)", "stages",
                                     "rendering processor")),
    "visa.paramset_layout": Key("str", "default", one_of("default", "compact", "wide"), "parameter set layout",
                                prov=Prov("derived", "sec. 2: 50 MB/s / 520 K polygons/s = 96.2 bytes per "
                                          "parameter set; visa/paramset.py lays the fields of sec. 3.1 out in "
                                          "96 (the 530 K parameter sets/s of sec. 7 would give 94.3)",
                                          "bytes", "network", shown="96 bytes (default)")),
    "visa.dirty_phong_pixels": Key("float", 4.0, gt(0), "dirty-phong vertex spacing budget, pixels"),
    "system.output": Key("str", "mono", one_of("mono", "stereo", "look-around"), "output mode"),
    "system.channels": Key("int", 1, between(1, 4), "VISA channels (default: from output)"),
    "system.manna_nodes": Key("int", 8, between(1, 1024), "MANNA nodes"),
    "system.setup": Key("str", "manna", one_of("manna", "dedicated"),
                        "where the parameter sets are computed: on the MANNA nodes (the paper's machine), "
                        "or by a dedicated setup processor in front of each VISA, fed compact vertex "
                        "records (sec. 7's 'specialized processor'; docs/architectures.md)"),
    "system.decomposition": Key("str", "channels", one_of("channels", "tiles", "depth"),
                                "how the VISAs share the views: one view per VISA (channels), each view's "
                                "screen split into one region per VISA (tiles, sort-first), or each VISA "
                                "drawing a share of the MANNA nodes, composited by depth (depth, sort-last)"),
    "setup.sets_per_s": Key("float", 2.4e6, gt(0), "dedicated setup processor: parameter sets per second",
                            prov=Prov("assumed", "a what-if: the processor sec. 7 asks for, built to "
                                      "feed VISA at the 2.4 M parameter sets/s the paper says it could "
                                      "take; lo half that, hi twice", "sets/s", "setup processor",
                                      lo=1.2e6, hi=4.8e6, applies=(("system.setup", "dedicated"),),
                                      prior="log-triangular", mode=2.4e6,
                                      prior_why="peaks at the rate it was built for, half as likely as twice")),
    "system.link_bandwidth": Key("float", 50e6, gt(0), "link bandwidth, bytes/s per direction",
                                 prov=Prov("paper", "sec. 2: 'The communication bandwidth per node amounts to "
                                           "2 x 50 Mbytes per second'; one link per node", "B/s", "network")),
    "system.link_latency": Key("float", 1e-6, ge(0), "link latency, s per hop",
                               prov=Prov("assumed", "not in the paper: a message head's way through one "
                                         "byte-wide crossbar, route byte, arbitration and acknowledgement, "
                                         "about 50 byte times of 20 ns = 1 us; lo 0.1 us (the route set-up "
                                         "alone), hi 5 us (a set-up driven by node software)", "s", "network",
                                         lo=0.1e-6, hi=5e-6, prior="log-triangular", mode=1e-6,
                                         prior_why="peaks at the 1 us estimate, symmetric in ratio over a range of 50x")),
    "system.topology": Key("str", "auto", one_of("auto", "single", "clustered"), "network topology"),
    "system.nodes_per_cluster": Key("int", 10, between(1, 15), "clustered topology: MANNA nodes per cluster crossbar",
                                    prov=Prov("paper", "sec. 2: each cluster's '16x16 crossbar switch ... "
                                              "interconnects 10 computation units'; its 'remaining six free "
                                              "links' go to six joining crossbars", "nodes", "network")),
    "system.grow_clusters": Key("bool", True, None, "clustered: more nodes per cluster when the VISAs would find no free port (false: an error)"),
    "system.visa_ports": Key("str", "joining", one_of("joining", "cluster"),
                             "clustered: the VISAs on free ports of the joining crossbars (sec. 2's 'free crossbar "
                             "links'), or on cluster ports as computation units (the 160-node reading: "
                             "configs/manna-paper-160.toml)"),
    "system.batch_timeout": Key("float", 50e-6, gt(0), "a node sends a partial batch this long after its first parameter set, s",
                                prov=Prov("assumed", "MANNA's software, not in the paper: a node flushes a "
                                          "partial message on a timer; 50 us, under half the 123 us a full "
                                          "64-set message takes at 50 MB/s, so a slow node's output does not "
                                          "wait behind it; lo 10 us, hi 200 us", "s", "network", lo=10e-6,
                                          hi=200e-6, prior="log-uniform",
                                          prior_why="software's choice, any factor of two as likely")),
    "system.batch_size": Key("int", 64, between(1, 65536), "parameter sets per message",
                             prov=Prov("assumed", "MANNA's software, not in the paper: 64 x 96 B = 6 KB "
                                       "messages, so a message's 1 us set-up is under 1 % of its 123 us on "
                                       "the link; lo 16 (1.5 KB), hi 256 (24 KB)", "parameter sets",
                                       "network", lo=16, hi=256, prior="log-uniform",
                                       prior_why="software's choice, any factor of two as likely")),
    "system.rm_every_frame": Key("bool", False, None, "recompute the reflectance map every frame"),
    "stereo.eye_separation": Key("float", 0.1, ge(0), "distance between the eyes, world units"),
    "stereo.convergence": Key("float", 3.0, gt(0), "distance of zero parallax, world units"),
    "look_around.fov_x_deg": Key("float", 0.0, ge_lt(0, 180), "angle between channels, degrees (0: each channel's horizontal fov)"),
    "manna.clock_hz": Key("float", 50e6, gt(0), "MANNA CPU clock",
                          prov=Prov("assumed", "sec. 2 names the i860XP, not its clock; it was made for 40 and "
                                    "50 MHz, and a machine built as a supercomputer takes the faster part: "
                                    "50 MHz; lo 40 MHz", "Hz", "MANNA", lo=40e6, hi=50e6,
                                    prior="levels", levels=((40e6, 1), (50e6, 1)),
                                    prior_why="the two parts the i860XP was sold as, equally weighted")),
    "manna.cpus_per_node": Key("int", 2, between(1, 2), "CPUs per node",
                               prov=Prov("paper", "sec. 2: 'a dual-i860XP processor shared memory "
                                         "architecture', both 'operating totally symmetrical'", "CPUs", "MANNA")),
    "manna.cycles_transform": Key("float", 64.0, ge(0), "i860 cycles per vertex: 4x4 position, 3x3 normal, 1/w",
                                  prov=_i860("4x4 position 28 flops + 3x3 normal 15 + 1/w by "
                                             "Newton-Raphson 20: 64 per vertex", 32.0, 128.0)),
    "manna.cycles_cull": Key("float", 20.0, ge(0), "cycles per triangle: back-face test",
                             prov=_i860("homogeneous 3x3 determinant, 14 flops + branch: 20", 10.0, 40.0)),
    "manna.cycles_clip": Key("float", 40.0, ge(0), "cycles per front-facing triangle: frustum tests",
                             prov=_i860("6 plane tests x 3 vertices: 40", 20.0, 80.0)),
    "manna.cycles_clip_straddle": Key("float", 600.0, ge(0), "extra cycles per triangle that must be clipped",
                                      prov=_i860("Sutherland-Hodgman against the planes crossed, then a "
                                                 "fan: 600", 300.0, 1200.0)),
    "manna.cycles_setup": Key("float", 280.0, ge(0), "cycles per parameter set: setup and packing",
                              prov=_i860("sort 10, 3 reciprocals 60, edges 15, planes 64, 18 "
                                         "conversions 72, packing + checksum 48: 280", 140.0, 560.0)),
    "manna.cycles_vertex_record": Key("float", 24.0, ge(0), "cycles per vertex: its record for the dedicated setup processor (system.setup = dedicated)",
                                      prov=_i860("x, y snapped to 1/256 px, z and three 16-bit normal "
                                                 "components: 6 float->fixed conversions with clamps "
                                                 "4 each: 24, once per transformed vertex", 12.0, 48.0,
                                                 (("system.setup", "dedicated"),))),
    "manna.cycles_triangle_record": Key("float", 20.0, ge(0), "cycles per triangle: its index record for the dedicated setup processor",
                                        prov=_i860("3 vertex look-ups in the batch's index table "
                                                   "(hash, compare, store) 5 each + control byte 5: 20",
                                                   10.0, 40.0, (("system.setup", "dedicated"),))),
    "manna.cycles_sort": Key("float", 16.0, ge(0), "cycles per parameter set: the tiles decomposition's region test",
                             prov=_i860("the triangle's bounding box (4 compares, in setup's sort) "
                                        "against the tile grid: 2 divides by table + 8 compares and "
                                        "the destination mask: 16", 8.0, 32.0,
                                        (("system.decomposition", "tiles"),))),
    "manna.cycles_rm_entry": Key("float", 60.0, ge(0), "cycles per reflectance-map entry",
                                 prov=_i860("tan, normalise, table pow: 60 per entry", 30.0, 120.0)),
    "manna.cycles_rm_light": Key("float", 60.0, ge(0), "extra cycles per RM entry and light",
                                 prov=_i860("N.L, R.V and the highlight: 60 per entry and light", 30.0, 120.0)),
}


#: Model constants that are not config keys: name -> (value, as the layer
#: that uses it holds it, provenance).  With the keys' prov above, the one
#: registry docs/models.md and `mannavisa study constants` print.
FIXED: dict[str, tuple[Any, Prov]] = {
    "visa.banks": (BANKS, Prov("paper", "sec. 6, Figure 10a: 'eight identical memory banks (A-Bank, ..., "
                               "H-Bank)', each with an upper and a lower half (double buffering)", "banks",
                               "frame buffer")),
    "visa.bank_busy": (BANKS, Prov("derived", "sec. 6: eight banks written in turn 25 ns apart give 40 M "
                                   "pixels/s only if one write keeps a bank busy 8 x 25 ns = 200 ns (faster "
                                   "banks would need no interleave): t_bank = 8 x visa.t_fb_write",
                                   "x t_fb_write", "frame buffer", shown="8 x t_fb_write = 200 ns")),
    "visa.fcm_segments": (fx.fcm_segments(fx.FCM_BITS_DEFAULT),
                          Prov("derived", "Figure 8: a 2-bit FCM has 3 segments, 2^bits - 1, the most that "
                               "keep FC different from every FCM entry at a frame's start: 2^8 - 1 = 255; "
                               "one segment is initialised per frame", "segments", "Z-filter")),
    "visa.z_bits": (fx.Z_BITS, Prov("paper", "sec. 5: 'the entire 24-bit z-memory'", "bits", "Z-filter",
                                    timing=False)),
    "visa.rm_maps": (RM_SLOTS, Prov("paper", "sec. 3.3: 'the VISA shader hardware contains up to eight RM's'",
                                    "maps", "shader", timing=False)),
    "network.crossbar_ports": (PAPER_PORTS, Prov("paper", "sec. 2: 'a byte-wide 16x16 crossbar switch'",
                                                 "ports", "network")),
    "setup.vertex_record_bytes": (2 * fx.VREC_XY_BYTES + fx.VREC_Z_BYTES + 3 * fx.VREC_VALUE_BYTES,
                                  Prov("assumed", "system.setup = dedicated, a what-if the paper does not "
                                       "specify: x, y snapped to 1/256 px in 22 bits (3 bytes each, up to 8192 px), z in "
                                       "32, the normal in the shader's 16-bit paths (Figure 6); "
                                       "reflectance-map shading's record (visa.setupproc: 12 for Gouraud "
                                       "under white light, 14 polar angles); lo 12: 16-bit x, y with 4 "
                                       "sub-pixel bits, hi 24: 32-bit x, y", "bytes", "setup processor",
                                       lo=12, hi=24, shown="16 bytes (reflectance map)",
                                       prior_why="each width as likely (not swept: not a config key)")),
    "compositing.pixel_bytes": (fx.COMPOSE_PIXEL_BYTES,
                                Prov("derived", "system.decomposition = depth: a written pixel's 24-bit "
                                     "colour (3 x 8 bits, Figure 10) and its 24-bit z (sec. 5): 48 / 8 = 6 "
                                     f"bytes, + a {fx.COMPOSE_RUN_BYTES}-byte header per run of a scanline",
                                     "bytes", "compositing")),
    "manna.rm_word_bytes": (RM_WORD, Prov("derived", "Figure 6's 16-bit shader paths: an RM entry (the "
                                          "12-bit lightness, visa.fixedpoint) travels as one 16-bit word, "
                                          f"16 / 8 = 2 bytes, + a {RM_HEADER}-byte header per map", "bytes",
                                          "MANNA")),
}


def model_constants() -> list[dict]:
    """Every model constant with its provenance, config keys first (in
    schema order), then FIXED: key, value, shown, unit, provenance,
    source, lo and hi (assumed only), group, config_key, timing."""
    out = []
    items = [(k, key.default, key.prov, True) for k, key in SCHEMA.items() if key.prov is not None]
    items += [(k, v, pv, False) for k, (v, pv) in FIXED.items()]
    for k, value, pv, is_key in items:
        row = {"key": k, "value": value, "shown": pv.shown, "unit": pv.unit, "provenance": pv.kind,
               "source": pv.source, "group": pv.group, "config_key": is_key, "timing": pv.timing,
               "applies": [list(a) for a in pv.applies]}
        if pv.kind == "assumed":
            row["lo"], row["hi"] = pv.lo, pv.hi
            row.update(prior=pv.prior, mode=pv.mode, levels=[list(x) for x in pv.levels],
                       prior_why=pv.prior_why)
        out.append(row)
    return out


def _sections(schema: dict[str, Key]) -> set[str]:
    out = set()
    for path in schema:
        parts = path.split(".")
        out.update(".".join(parts[:i]) for i in range(1, len(parts)))
    return out


# --- cross-key checks: fn(cfg, explicit) -> None | (keys, message) -----------

def _view_problem(eye, target, up, names=("camera.eye", "camera.target", "camera.up")):
    """The reason eye, target, up make no camera (look_at), or None."""
    d = [t - e for t, e in zip(target, eye)]
    nd = math.hypot(*d)
    if eye == target or not nd > 0.0 or not math.isfinite(nd):
        return (f"{names[0]} and {names[1]} must differ, got {_fmt(list(eye))} and {_fmt(list(target))}")
    f = [x / nd for x in d]
    s = math.hypot(f[1] * up[2] - f[2] * up[1], f[2] * up[0] - f[0] * up[2], f[0] * up[1] - f[1] * up[0])
    if not (s > 1e-12 and s > 1e-9 * math.hypot(*up)):
        return (f"{names[2]}: must not be parallel to the view direction "
                f"({names[1]} - {names[0]}), got up {_fmt(list(up))}")
    return None


def _check_camera(cfg: dict, explicit: set[str]):
    cam = cfg["camera"]
    if not cam["far"] > cam["near"]:
        return (("camera.far", "camera.near"),
                f"camera.far: must be greater than camera.near ({_fmt(cam['near'])}), got {_fmt(cam['far'])}")
    bad = _view_problem(cam["eye"], cam["target"], cam["up"])
    if bad:
        return (("camera.up", "camera.eye", "camera.target"), bad)
    return None


def _increasing(keys, path: str):
    """Key frames strictly increasing: the message naming the first that
    is not, or None."""
    for i in range(1, len(keys)):
        a, b = keys[i - 1]["frame"], keys[i]["frame"]
        if b <= a:
            how = "repeats" if b == a else "comes before"
            return (f"{path}[{i}].frame: {how} {path}[{i - 1}].frame ({a}); "
                    f"keys must have strictly increasing frames, got {b}")
    return None


def _check_camera_keys(cfg: dict, explicit: set[str]):
    keys = cfg["camera"]["keys"]
    if not keys:
        return None
    for k in ("camera.eye", "camera.target", "camera.up"):
        if k in explicit:
            return ((k, "camera.keys"), f"{k}: not used with [[camera.keys]] (each key gives "
                                        "its eye, target and up)")
    bad = _increasing(keys, "camera.keys")
    if bad:
        return (("camera.keys",), bad)
    for i, k in enumerate(keys):
        p = f"camera.keys[{i}]"
        bad = _view_problem(k["eye"], k["target"], k["up"], (f"{p}.eye", f"{p}.target", f"{p}.up"))
        if bad:
            return (("camera.keys",), bad)
    # every frame between the first and the last key must give a camera
    frames, vals = camerapath.key_arrays(keys)
    for a in range(int(frames[0]), int(frames[-1]) + 1, 65536):
        f = np.arange(a, min(a + 65536, int(frames[-1]) + 1))
        v = camerapath.interpolate(frames, vals, f)
        d = v[:, 1] - v[:, 0]
        nd = np.linalg.norm(d, axis=1)
        s = np.linalg.norm(np.cross(d / np.where(nd > 0, nd, 1.0)[:, None], v[:, 2]), axis=1)
        ok = (nd > 1e-12) & (s > 1e-9)
        if not ok.all():
            j = int(np.argmin(ok))
            i = int(np.searchsorted(frames, f[j], side="right")) - 1
            return (("camera.keys",), f"camera.keys[{i}]..[{i + 1}]: the path between them passes "
                                      f"through its target or looks along up at frame {int(f[j])}")
    return None


#: [scene] keys of the single-mesh form, which [[scene.objects]] replaces
SINGLE_MESH_KEYS = ("scene.mesh", "scene.hue", "scene.saturation", "scene.transform",
                    "scene.spin_deg_per_frame", "scene.material.ka", "scene.material.kd",
                    "scene.material.ks", "scene.material.shininess",
                    *(f"scene.{k}" for k in TEXTURE_SCHEMA))


def _check_objects(cfg: dict, explicit: set[str]):
    objs = cfg["scene"]["objects"]
    if not objs:
        return None
    for k in SINGLE_MESH_KEYS:
        if k in explicit:
            return ((k, "scene.objects"), f"{k}: not used with [[scene.objects]] (give each object "
                                          f"its own {k.split('.', 1)[1]})")
    for i, o in enumerate(objs):
        bad = _increasing(o["keys"], f"scene.objects[{i}].keys")
        if bad:
            return (("scene.objects",), bad)
        for j, k in enumerate(o["keys"]):
            m = np.asarray(k["transform"], np.float64)
            p = f"scene.objects[{i}].keys[{j}].transform"
            if not np.array_equal(m[3], [0.0, 0.0, 0.0, 1.0]):
                return (("scene.objects",), f"{p}: must be affine (last row [0, 0, 0, 1]), "
                                            f"got last row {_fmt(list(m[3]))}")
            if not abs(np.linalg.det(m[:3, :3])) > 1e-12:
                return (("scene.objects",), f"{p}: must be invertible (its 3x3 part is singular)")
    if cfg["visa"]["shading"] == "fast-phong":
        # one extension record width per stream: as many lights everywhere
        n = {len(cfg["scene"]["lights"] if o["lights"] is None else o["lights"]) for o in objs}
        if len(n) > 1:
            return (("scene.objects", "visa.shading"),
                    "visa.shading: fast-phong needs the same number of lights on every object "
                    f"(its extension record holds one coefficient set per light), got {sorted(n)}")
    return None


CHANNELS = {"mono": (1, 1), "stereo": (2, 2), "look-around": (2, 4)}
DEFAULT_CHANNELS = {"mono": 1, "stereo": 2, "look-around": 4}


def _check_view_channels(cfg: dict, explicit: set[str]):
    sysc = cfg["system"]
    out = sysc["output"]
    if "system.channels" not in explicit:
        sysc["channels"] = DEFAULT_CHANNELS[out]
        return None
    lo, hi = CHANNELS[out]
    n = sysc["channels"]
    if not lo <= n <= hi:
        need = (f"{lo} channel" + "s" * (lo != 1)) if lo == hi else f"{lo}..{hi} channels"
        return (("system.channels", "system.output"),
                f"system.channels: output '{out}' needs {need}, got {n}")
    return None


#: VISAs per view (views: 1 mono, 2 stereo) a decomposition can split a
#: view over; tiles: the screen regions' grid (columns, rows)
TILE_GRID = {2: (2, 1), 3: (3, 1), 4: (2, 2)}


def decomposition_layout(cfg: dict) -> tuple[int, int]:
    """(views, VISAs per view) of the resolved config."""
    sysc = cfg["system"]
    if sysc["decomposition"] == "channels":
        return int(sysc["channels"]), 1
    views = CHANNELS[sysc["output"]][0]
    return views, int(sysc["channels"]) // views


def _check_decomposition(cfg: dict, explicit: set[str]):
    sysc = cfg["system"]
    dec, out, n = sysc["decomposition"], sysc["output"], int(sysc["channels"])
    if dec == "channels":
        return None
    keys = ("system.decomposition", "system.channels", "system.output")
    if out == "look-around":
        return (keys, f"system.decomposition: {dec} splits mono or stereo views over several VISA; "
                      "look-around's channels are views of their own (use channels)")
    views = CHANNELS[out][0]
    if n < 2 * views or n % views:
        need = "2..4 VISA" if views == 1 else "4 VISA (two per eye)"
        return (keys, f"system.decomposition: {dec} with output '{out}' needs {need} in "
                      f"system.channels, got {n}")
    cols, rows = TILE_GRID[n // views]
    w, h = int(cfg["display"]["width"]), int(cfg["display"]["height"])
    if dec == "tiles" and (w < cols or h < rows):
        return (("system.decomposition", "display.width", "display.height"),
                f"system.decomposition: tiles of {cols} x {rows} regions need a display of at least "
                f"{cols} x {rows} pixels, got {w} x {h}")
    return None


def _check_channels(cfg: dict, explicit: set[str]):
    if cfg["system"]["decomposition"] != "channels":
        if "system.channels" not in explicit:
            cfg["system"]["channels"] = DEFAULT_CHANNELS[cfg["system"]["output"]]
        return _check_decomposition(cfg, explicit)
    return _check_view_channels(cfg, explicit)


def _check_textures(cfg: dict, explicit: set[str]):
    """Texture files readable PNGs of at least 1x1, the shading able to
    take them, the texture memory large enough (visa.texture)."""
    sc = cfg["scene"]
    objs = sc["objects"] or [sc]
    shading_ = cfg["visa"]["shading"]
    for i, o in enumerate(objs):
        pre = f"scene.objects[{i}]." if sc["objects"] else "scene."
        where = ("scene.objects",) if sc["objects"] else ()
        for k, read in (("texture", image_of), ("bump", height_of)):
            if o.get(k):
                if shading_ in ("fast-phong", "polar-angle", "dirty-phong"):
                    return (where + ("visa.shading", pre + k),
                            f"{pre}{k}: visa.shading {shading_} takes no texture (its parameter sets carry "
                            "another extension record or are subdivided); use reflectance-map, gouraud "
                            "or phong")
                try:
                    read(o[k])
                except TextureError as e:
                    return (where + (pre + k,), f"{pre}{k}: {e}")
        if o.get("bump") and shading_ != "reflectance-map":
            return (where + ("visa.shading", pre + "bump"),
                    f"{pre}bump: bump mapping tilts the reflectance map's address: it needs visa.shading "
                    f"reflectance-map, got {shading_}")
    if cfg["system"].get("setup") == "dedicated" and any(o.get("texture") or o.get("bump") for o in objs):
        return (("system.setup",), "system.setup: the dedicated setup processor takes no textured "
                                   "objects (its vertex records carry no texture coordinates)")
    try:
        TextureMemory(cfg)
    except TextureError as e:
        return (("visa.texture_memory_kb",), str(e))
    return None


CHECKS: list[Callable[[dict, set[str]], Any]] = [_check_camera, _check_camera_keys, _check_objects,
                                                  _check_channels, _check_textures]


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
