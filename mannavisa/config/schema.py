"""The schema: Key (kind, default, check, doc, provenance) and Prov (a
model constant's provenance and prior); every key of a run's TOML
(SCHEMA), the tables inside it (lights, materials, textures, objects,
camera keys) and the model constants fixed by the design (FIXED), with
model_constants() listing every constant's provenance for `study
constants` and docs/models.md."""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable

from manna.node import RM_HEADER, RM_WORD
from network.model.topology import PAPER_PORTS
from visa import fixedpoint as fx
from visa import shading
from visa.framebuffer import BANKS
from visa.renderer import RM_SLOTS

from .constraints import (REQUIRED, _fmt, _mesh_check, at_most, between, each, ge, ge_lt, gt, nonzero,
                          one_of, one_of_int, strictly_between)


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


