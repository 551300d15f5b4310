"""``mannavisa study paper [--json]``: every figure the paper states,
measured now by running the emulator's own models (the runs and
measurements here; the table's rows in paper_table.py); the paper's
values are the only constants typed in.

Model no more than a scene needs (reported in ``study paper``): switches
no route crosses are not simulated (``stats["switches"]``), triangles
culled or outside every channel never cross a link (``triangle_fates``),
and the lazy reflectance map (``visa.rm_lazy``): the VISA kernel marks
every RM cell a frame's pixels read (frame stats ``rm_cells_addressed``;
``rm_cells_reference`` replays the same frame with the scalar references
of visa.scanline and visa.normal_shader, and tests/test_studies.py holds
the two together), which is the NE a lazy map computes instead of the
full 32,400.
"""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from simtime import to_seconds

from manna.costmodel import MannaCost
from manna.node import RM_HEADER, RM_WORD
from network.host.transport import InprocTransport
from network.model.topology import Topology
from visa import paramset
from visa.renderer import FastVisa
from visa.normal_shader import atan_table, normal_initializer, rm_address
from visa.scanline import pixel_coordinate_calculator, scanline_initializer

from ..config import load_config
from ..system.driver import FrameDriver
from ..system.run import run
from . import bands
from .assumptions import ASSUMPTIONS

# --- the paper's figures (the only numbers typed in) -------------------------
#: every figure the paper states that a row of the table compares with:
#: name -> (value in the row's unit, section, the words of docs/paper.md that
#: state it).  A row's "paper" value is one of these, by name (_row): no
#: figure the paper does not state can enter that column.
PAPER_FIGURES = {
    "polygons_per_s": (520e3, "sec. 2", "520 K polygons/s"),      # overall, MANNA -> VISA at 50 MB/s
    "paramsets_per_s": (530e3, "sec. 7", "530,000"),              # "about 530,000 parameter sets per second"
    "visa_max": (2.4e6, "sec. 2, sec. 7", "2.4 M polygons/s of 15 pixels"),
    "visa_more_than": (2e6, "abstract", "more than 2 M triangles/s"),          # a lower bound
    "visa_pixels": (40e6, "abstract", "nearly 40 M pixels/s"),                 # at the same polygons
    # sec. 4: one node updates the RM "in real time": update time / frame time <= 1
    "rm_realtime": (1.0, "sec. 4", "in MANNA one node does that in real time"),
    "fb_pixels_per_s": (40e6, "sec. 6", "40 M pixels/s"),         # even/odd interleave, 25 ns displacement
    "fcm_init_ms": (0.1, "sec. 5", "about 0.1 ms"),
    "image_bus_mb_s": (160.0, "sec. 6", "160 MB/s image bus"),                 # Figure 9               # Z-filter initialisation per frame
    "rm_speedup_small": (10.0, "sec. 4", "from 0.3 M to about 4 M shaded pixels, S runs from about 10 to 120"),
    "rm_speedup_large": (120.0, "sec. 4", "from 0.3 M to about 4 M shaded pixels, S runs from about 10 to 120"),
    "clusters": (10, "sec. 2", "10 clusters"),
    "crossbars": (16, "sec. 2", "(16 crossbars)"),
    "nodes": (160, "sec. 2", "The 160-node machine"),
    "units_per_cluster": (10, "sec. 2", "a crossbar joining 10 nodes"),
    "joining": (6, "sec. 2", "6 further crossbars"),
}
PAPER_POLYGONS_PER_S = PAPER_FIGURES["polygons_per_s"][0]
PAPER_PARAMSETS_PER_S = PAPER_FIGURES["paramsets_per_s"][0]
PAPER_LINK_BANDWIDTH = 50e6         # bytes/s per direction (sec. 2)
PAPER_VISA_MAX = PAPER_FIGURES["visa_max"][0]      # polygons/s at 15 pixels per polygon
PAPER_RM_ENTRIES = 180 * 180        # 32,400 (sec. 4)
PAPER_S_SMALL, PAPER_S_LARGE = PAPER_FIGURES["rm_speedup_small"][0], PAPER_FIGURES["rm_speedup_large"][0]
PAPER_CLUSTERS, PAPER_CROSSBARS = PAPER_FIGURES["clusters"][0], PAPER_FIGURES["crossbars"][0]
#: the paper's qualitative claim: the link limits, VISA alone takes more than
#: this many times the link-limited rate (2.4 M / 520 K = 4.6)
CLAIM_FACTOR = 4.0

# =============================================================================
# the paper table
# =============================================================================

def _cfg(config: str | None, sets: list[str]) -> dict:
    # the paper's workloads are laid out for the camera as given (camera.fit)
    return load_config(config, ["camera.fit=off", *sets])


def _configs_dir() -> Path:
    return Path(__file__).resolve().parents[2] / "configs"


def render_once(cfg: dict):
    """One frame of the mono channel through the single-process frame
    driver; returns (VISA stats, unpacked fields, geometry stats, renderer)."""
    drv = FrameDriver(cfg, channels=1)
    cf, = drv.frame(0)
    st = dict(cf.stats)
    st["triangles"] = len(drv.mesh.faces)
    st["coloured"] = bool(drv.scene.lightings[cf.name].coloured)
    fields = paramset.unpack(cf.out.packed, cfg["visa"]["paramset_layout"])
    return st, fields, cf.out.stats, drv.visas[cf.name]


# --- lazy reflectance map: which RM cells does a frame address? --------------

def lazy_rm_entries(st: dict, coloured: bool = False) -> int:
    """Entries a lazy map must compute for one frame: the RM cells the
    frame's pixels addressed (the kernel marks every cell it reads,
    visa.fast.kernel rm_touch -> frame stats "rm_cells_addressed"), times the
    maps (3 for coloured light)."""
    return int(st["rm_cells_addressed"]) * (3 if coloured else 1)


def rm_cells_reference(fields: dict, cfg: dict) -> tuple[set, int]:
    """Scalar reference of the cells a frame addresses (small displays
    only): the SI and PCC (visa.scanline), the normal vector initializer
    and rm_address (visa.normal_shader) and the Z-filter's LESS test from a
    frame start (every FCM entry stale), one pixel at a time; returns
    ({(j, i)} cells, pixels shaded).  tests/test_studies.py holds the
    kernel's count against it."""
    w = int(cfg["display"]["width"])
    n = int(cfg["visa"]["rm_size"])
    bits = int(cfg["visa"]["atan_bits"])
    tab = atan_table(n, bits)
    zbuf: dict[int, int] = {}
    cells = set()
    shaded = 0
    for k in range(len(fields["ctrl"])):
        p = {name: (tuple(int(x) for x in fields[name][k]) if fields[name].ndim > 1 else int(fields[name][k]))
             for name in paramset.FIELDS}
        c = p["ctrl"]
        ztest, zwrite = bool(c & paramset.ZTEST_BIT), bool(c & paramset.ZWRITE_BIT)
        pcc = pixel_coordinate_calculator(p, w)
        for row, a, b, n0 in normal_initializer(p, scanline_initializer(p, w)):
            nv = list(n0)
            for x in range(a, b):
                _, _, z = next(pcc)
                pix = row * w + x
                if not ztest or pix not in zbuf or z < zbuf[pix]:
                    if zwrite:
                        zbuf[pix] = z
                    shaded += 1
                    if c & paramset.MODE_MASK == 0:
                        cells.add(rm_address(nv, tab, n, bits))
                nv = [nv[q] + p["dndx"][q] for q in range(3)]
    return cells, shaded


# --- triangles that never cross a link ----------------------------------------

def triangle_fates(run_obj) -> dict:
    """Over every MANNA node of a finished run (last frame): triangles in,
    and those that produced no parameter set for any channel (never cross a
    link), split into culled in every channel / culled or outside every
    channel / front-facing and inside but covering no pixel centre."""
    tot = {"triangles": 0, "never_sent": 0, "culled_everywhere": 0, "outside_everywhere": 0,
           "empty": 0, "parameter_sets": 0}
    for node in run_obj.nodes.values():
        n = node.n_faces
        sent = np.zeros(n, bool)
        fates = []
        for st in node.stats:
            src = np.asarray(st["pset_source"], np.int64)
            sent[src] = True
            fates.append(np.asarray(st["fate"]))
            tot["parameter_sets"] += len(src)
        fates = np.array(fates)
        culled = (fates <= 1).all(axis=0)
        outside = (fates <= 2).all(axis=0) & ~culled
        never = ~sent
        tot["triangles"] += n
        tot["never_sent"] += int(never.sum())
        tot["culled_everywhere"] += int((never & culled).sum())
        tot["outside_everywhere"] += int((never & outside).sum())
        tot["empty"] += int((never & ~culled & ~outside).sum())
    return tot


# --- measurements ---------------------------------------------------------------

# Scenes (documented choices; the paper gives none):
#  overall: configs/mono.toml (1280x1024, 8 nodes, 50 MB/s) with 14-pixel
#     triangles so >= 40 K are visible, 2 frames.
MONO_SETS = ["scene.polygon_pixels=14"]
#  RM speed-up: every frame a new map (rm_every_frame), on 1280x1024, the
#     display VISA's image memory holds (16 MB, two halves of 2 M 32-bit
#     pixels, sec. 6).  Np counts the pixels the shader shades: with the
#     paper's order (shading beside the Z-filter, sec. 3.3; SHADE_HIDDEN)
#     every pixel the PCC generates, hidden ones too.  0.3 M: the default
#     sphere seen from 3.97 units (Np ~ 0.325 M, no overdraw: exactly 0.30 M
#     would give S = 9.26).  ~4 M: three nested spheres, each covering the
#     screen, seen from outside, drawn front to back (depth complexity 3:
#     1.31 M pixels pass the Z-filter, 2.6 M fail it: Np ~ 3 x 1.31 M = 3.9 M
#     = 120 x 32,400); "Np depends on the object's complexity" (sec. 4).
#     Larger triangles than 15 px keep them quick; S does not depend on it.
RM_SMALL_SETS = ["camera.eye=[0,0,3.97]", "scene.polygon_pixels=60", "system.rm_every_frame=true"]
#: radii of the nested spheres, eye at 2: each covers the screen; drawn front
#: to back, so the inner two fail the z test (hidden pixels)
RM_LAYERS = (1.45, 1.3, 1.15)
RM_LARGE_SETS = ["scene.objects=[" + ",".join(
    "{mesh='sphere', transform=[[%g,0,0,0],[0,%g,0,0],[0,0,%g,0],[0,0,0,1]]}" % (r, r, r) for r in RM_LAYERS)
    + "]", "camera.eye=[0,0,2]", "scene.polygon_pixels=400", "system.rm_every_frame=true"]
#: the model choice of sec. 3.3's order: the shader runs beside the Z-filter,
#: so it shades every generated pixel, hidden ones too (False: only the
#: visible ones, as a shader after the Z-filter would).  Neither the
#: pipeline's timing (one pixel per clock in both pipelines) nor an image
#: depends on it: it decides what S's Np counts.
SHADE_HIDDEN = True
#: VISA's image storage (sec. 6: 16 MB), double buffered, 32-bit pixels
IMAGE_STORAGE_BYTES, PIXEL_BYTES = 16 << 20, 4
#  frame-buffer bandwidth: the sphere close up (eye at 1.6 fills the whole
#     640x512 screen) in ~5000-pixel triangles.
FB_LARGE_SETS = ["camera.eye=[0,0,1.6]", "scene.polygon_pixels=5000",
                 "display.width=640", "display.height=512"]
#  the paper's machine, both readings: configs/manna-paper-100.toml (100
#     nodes, 16 crossbars) and configs/manna-paper-160.toml (156 nodes + 4
#     VISA, 22 crossbars), on
#     a ring around the viewer: the eye at the centre of the built-in torus
#     (R = 1, r = 0.35, about the up axis), whose inner wall faces the eye in
#     every horizontal direction, so 1, 2 and 4 channels (mono, stereo,
#     look-around) each get the same load; 3-pixel triangles on 320x256 (the
#     figure depends on the triangles per node, not on the display size).
RING_SETS = ["scene.mesh=torus", "camera.eye=[0,0,0]", "camera.target=[0,0,-1]",
             "scene.polygon_pixels=3", "display.width=320", "display.height=256"]
OUTPUTS = {1: "mono", 2: "stereo", 4: "look-around"}
#: the stages each prediction's measurement passes through, whose assumed
#: constants its band sweeps: the VISA-alone figures run the rendering
#: processor only (MANNA's setup carries no time in the single-process
#: driver); parameter sets per link-busy second, the network and the
#: nodes' batching (link busy = bytes / bandwidth: MANNA's cycle counts move
#: when messages are ready, not how long they hold a link; no back-pressure
#: reaches the links from VISA).  study sensitivity sweeps every assumed
#: constant against every figure.
VISA_STAGE = "visa."


def _run(cfg, frames, shade=True, mesh=None):
    return run(cfg, InprocTransport(), frames, shade=shade, mesh=mesh)


def run_figures(cfg: dict, frames: int, shade: bool = True, mesh=None) -> dict:
    """The distributed emulation (run --embedded path): polygons/s, the
    bottleneck and parameter sets per busy second of the busiest link."""
    stats, r = _run(cfg, frames, shade, mesh)
    link = max(stats["links"], key=lambda l: l["utilization"])
    total = float(sum(stats["virtual_time_s"]))
    busy = link["utilization"] * total
    return {"polygons_per_s": stats["polygons_per_s"],
            "paramsets_per_link_s": stats["parameter_sets"] / busy if busy > 0 else 0.0,
            "link": link["name"], "bottleneck": stats["bottleneck"], "stats": stats, "run": r}


def visa_rates(st: dict) -> dict:
    """A VISA frame's rates: parameter sets and pixels written per second
    of VISA time less the per-frame FCM init and pipeline drain."""
    t = st["visa_time_s"] - st["fcm_init_s"] - st["pipeline_drain_s"]
    return {"polygons_per_s": st["parameter_sets"] / t if t > 0 else 0.0,
            "pixels_per_s": st["pixels_written"] / t if t > 0 else 0.0, "visa_time_s": t}


def render_packed(cfg: dict, packed) -> dict:
    """Frame stats of one VISA (timing only) rendering packed parameter sets."""
    vr = FastVisa(cfg, shade=False)
    vr.begin_frame()
    vr.render(packed)
    st = vr.end_frame()
    st["visa_time_s"] = to_seconds(vr.t)
    return st


def measure_overall(frames: int = 2) -> dict:
    cfg = _cfg(str(_configs_dir() / "mono.toml"), MONO_SETS)
    # timing only (no colour: the same coverage, counters and times), as the
    # machine runs below: the study reads figures, not images
    o = run_figures(cfg, frames, shade=False)
    o.update({"parameter_sets_per_frame": o["stats"]["parameter_sets"] / frames,
              "switches": o["stats"]["switches"], "fates": triangle_fates(o.pop("run")), "frames": frames})
    return o


def measure_visa(sets=(), config=None) -> dict:
    """The mono VISA alone on the default 15-pixel sphere (1280x1024)."""
    cfg = _cfg(config, list(sets))
    st, fields, gst, vr = render_once(cfg)
    v = cfg["visa"]
    out = visa_rates(st)
    out.update({"stall_s": st["fb_stall_s"], "stall_cycles": st["fb_stall_s"] / float(v["t_pixel"]),
                "fcm_init_s": st["fcm_init_s"], "stats": st, "cfg": cfg, "fields": fields,
                "packed": paramset.pack(fields, v["paramset_layout"])})
    return out


def shaded_pixels(st: dict, shade_hidden: bool = SHADE_HIDDEN) -> int:
    """Np: the pixels the shader shades in a frame (SHADE_HIDDEN)."""
    return int(st["pixels_generated"] if shade_hidden else st["pixels_written"])


def measure_rm(sets, shade_hidden: bool = SHADE_HIDDEN) -> dict:
    cfg = _cfg(None, list(sets))
    st, fields, gst, vr = render_once(cfg)
    ne = int(st["rm_entries_computed"])
    needed = lazy_rm_entries(st, st["coloured"])
    maps = 3 if st["coloured"] else 1
    npx = shaded_pixels(st, shade_hidden)
    w, h = int(cfg["display"]["width"]), int(cfg["display"]["height"])
    return {"np": npx, "np_visible": int(st["pixels_written"]), "np_generated": int(st["pixels_generated"]),
            "ne": ne, "S": npx / ne if ne else math.nan,
            "S_visible": st["pixels_written"] / ne if ne else math.nan,
            "image_bytes": 2 * w * h * PIXEL_BYTES,
            "ne_lazy": needed, "S_lazy": npx / needed if needed else math.nan,
            "rm_link_bytes": ne * RM_WORD + maps * RM_HEADER,
            # a sparse map travels as a presence bit per cell + the addressed entries
            "rm_link_bytes_lazy": needed * RM_WORD + maps * (RM_HEADER + math.ceil(
                int(cfg["visa"]["rm_size"]) ** 2 / 8)),
            "display": f"{cfg['display']['width']}x{cfg['display']['height']}"}


def machine_topology(config: str) -> Topology:
    """The crossbar network a machine config builds (as system.run does)."""
    s = _cfg(str(_configs_dir() / config), [])["system"]
    return Topology.build(s["topology"], int(s["manna_nodes"]), int(s["channels"]),
                          nodes_per_cluster=int(s["nodes_per_cluster"]), grow=bool(s["grow_clusters"]),
                          visa_ports=s["visa_ports"])


#: the two readings of sec. 2's machine: which figures each config is built
#: from (calibrations) and which follow from those by arithmetic
#: (consistency checks: the words the reading breaks show as a ratio != 1)
READINGS = {
    "100": {"config": "manna-paper-100.toml",
            "built_from": ("clusters", "units_per_cluster", "joining"),
            "honours": "'10 clusters', '10 computation units' each, 'six free links' to 'six additional' "
                       "crossbars, the VISAs on 'free crossbar links'",
            "breaks": "'160 nodes' (10 x 10 = 100)"},
    "160": {"config": "manna-paper-160.toml",
            "built_from": ("nodes", "units_per_cluster", "joining"),
            "honours": "'160 nodes' (156 MANNA nodes + 4 VISA as computation units), '10 computation "
                       "units' each, 'six free links' to 'six additional' crossbars (all 96 ports used)",
            "breaks": "'10 clusters' (160 / 10 = 16) and the VISAs on 'free crossbar links' (none is free)"},
}


def machine_figures(topo: Topology) -> dict:
    """The machine's counts the paper states: computation units (nodes and
    VISAs on cluster ports), clusters, units per cluster, joining and all
    crossbars."""
    on_cluster = [v for v in topo.visas if topo.neighbours(v)[0] in topo.clusters]
    return {"nodes": len(topo.nodes) + len(on_cluster), "clusters": len(topo.clusters),
            "units_per_cluster": topo.nodes_per_cluster, "joining": len(topo.joining),
            "crossbars": len(topo.switches),
            "free_joining_ports": sum(topo.ports - len(topo.neighbours(j)) for j in topo.joining)}


def measure_machine(channels: int, frames: int = 2, sets=RING_SETS, config="manna-paper-100.toml") -> dict:
    cfg = _cfg(str(_configs_dir() / config),
               list(sets) + [f"system.output={OUTPUTS[channels]}", f"system.channels={channels}"])
    stats, r = _run(cfg, frames, shade=False)
    return {"polygons_per_s": stats["polygons_per_s"], "bottleneck": stats["bottleneck"],
            "utilization": stats["utilization"], "switches": stats["switches"],
            "fates": triangle_fates(r),
            "per_channel": {c: v["parameter_sets"] for c, v in stats["per_frame"][-1]["channels"].items()}}


# --- bands of the predictions ------------------------------------------------------

#: joint samples behind each prediction's band in `study paper` (`study
#: validate` and `study sensitivity` take --samples)
PAPER_SAMPLES, PAPER_SEED = 256, 0
#: the study assumptions the VISA-alone figures depend on (besides visa.*)
VISA_ASSUMPTIONS = ("study.polygon_aspect", "study.fcm_display")
#: the constants one node's RM update time depends on
RM_STAGE = ("manna.clock_hz", "manna.cycles_rm_entry", "manna.cycles_rm_light", "study.frame_time")


def _scene_sets(sets):
    return [t for t in sets if t.startswith("scene.")]


class VisaPoints:
    """The 15-px VISA alone at points of the rendering processor's assumed
    constants and the study's (the test polygons' shape, the display
    behind t_pixel), timing only, in this process: one set-up per
    scene, then the frame's parameter sets re-rendered."""

    def __init__(self, sets=()):
        self.sets = list(sets)
        self.consts = [c for c in bands.assumed() if c.key.startswith(VISA_STAGE) or c.key in VISA_ASSUMPTIONS]
        self._packed = {}

    def __call__(self, point: dict) -> dict:
        over = bands.overrides(point, self.consts)
        scene = tuple(_scene_sets(over))
        if scene not in self._packed:
            cfg = _cfg(None, self.sets + list(scene))
            st, fields, _, _ = render_once(cfg)
            self._packed[scene] = paramset.pack(fields, cfg["visa"]["paramset_layout"])
        return visa_rates(render_packed(_cfg(None, self.sets + over), self._packed[scene]))


def rm_update(values: dict) -> dict:
    """One node's RM update (manna.costmodel: 32,400 entries, one light,
    both CPUs) and its share of a frame time (study.frame_time)."""
    cfg = _cfg(None, [f"{k}={v!r}" for k, v in values.items() if k.startswith("manna.")])
    t = MannaCost(cfg).rm_seconds(PAPER_RM_ENTRIES, 1)
    ft = values.get("study.frame_time", ASSUMPTIONS["study.frame_time"].value)
    return {"rm_update_s": t, "frame_time_s": ft, "rm_update_frames": t / ft}


def sampled(consts, evaluate, figures, n=PAPER_SAMPLES, seed=PAPER_SEED) -> dict:
    """Per figure: the values at n joint samples of the priors and the
    corner envelope (baseline, one-at-a-time ends, the two corners):
    {figure: {"samples": [...], "band": (5 %, 95 %), "envelope": (lo, hi)}}."""
    memo = {}

    def ev(point):
        key = tuple(sorted(point.items()))
        if key not in memo:
            memo[key] = evaluate(point)
        return memo[key]
    joint = [ev(p) for _, _, p in bands.joint_points(consts, n, seed)]
    rows = [{"kind": k, "label": lab, **ev(p)} for k, lab, p in [bands.baseline_point()] + bands.oat_points(consts)]
    out = {}
    for f in figures:
        corner = [{f: ev(p)[f]} for _, _, p in bands.corner_points(consts, rows, f)]
        vals = [r[f] for r in joint]
        out[f] = {"samples": vals, "band": bands.quantile_band(vals), "envelope": bands.band(rows + corner + joint, f)}
    return out


def _swept(consts) -> str:
    return ", ".join(c.key.split(".", 1)[1] for c in consts)


def fmt_rate(y, _pos=None):
    """1.2 M, 520 K: a rate for tables and chart axes."""
    if y >= 1e6:
        return f"{y / 1e6:g} M"
    if y >= 1e3:
        return f"{y / 1e3:g} K"
    return f"{y:g}"
