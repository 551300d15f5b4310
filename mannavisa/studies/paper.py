"""``mannavisa study paper [--json]``: every figure the paper states,
measured now by running the emulator's own models (``paper_rows``); the
paper's values are the only constants typed in.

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
from tqdm import tqdm

from manna.node import RM_HEADER, RM_WORD
from network.host.transport import InprocTransport
from network.model.topology import Topology
from visa import paramset
from visa.normal_shader import atan_table, normal_initializer, rm_address
from visa.scanline import pixel_coordinate_calculator, scanline_initializer

from ..config import load_config
from ..system.driver import FrameDriver
from ..system.run import run

# --- the paper's figures (the only numbers typed in) -------------------------
PAPER_POLYGONS_PER_S = 520e3        # overall, MANNA -> VISA at 50 MB/s (sec. 2)
PAPER_PARAMSETS_PER_S = 530e3       # "about 530,000 parameter sets per second"
PAPER_LINK_BANDWIDTH = 50e6         # bytes/s per direction
PAPER_PARAMSET_BYTES = 96           # 50e6 / 520e3
PAPER_VISA_MAX = 2.4e6              # polygons/s at 15 pixels per polygon
PAPER_FB_PIXELS_PER_S = 40e6        # even/odd interleave, 25 ns displacement
PAPER_FCM_INIT_S = 0.1e-3           # Z-filter initialisation per frame
PAPER_RM_ENTRIES = 180 * 180        # 32,400
PAPER_S_SMALL, PAPER_S_LARGE = 10.0, 120.0   # 0.3 M and ~4 M shaded pixels
PAPER_CLUSTERS, PAPER_CROSSBARS = 10, 16     # the 160-node MANNA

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
#  RM speed-up: the default sphere, every frame a new map (rm_every_frame),
#     seen from 3.97 units on 1280x1024 (Np ~ 0.325 M shaded pixels: the
#     paper's "0.3 M -> ~10"; exactly 0.30 M would give S = 9.26) and from
#     2.4 units on a 2560x2048 display (Np ~ 3.89 M = 120 x 32,400; 1280x1024
#     holds only 1.31 M pixels and a convex sphere has no overdraw).
#     Larger triangles than 15 px keep them quick; S does not depend on it.
RM_SMALL_SETS = ["camera.eye=[0,0,3.97]", "scene.polygon_pixels=60", "system.rm_every_frame=true"]
RM_LARGE_SETS = ["camera.eye=[0,0,2.4]", "display.width=2560", "display.height=2048",
                 "scene.polygon_pixels=200", "system.rm_every_frame=true"]
#  frame-buffer bandwidth: the sphere close up (eye at 1.6 fills the whole
#     640x512 screen) in ~5000-pixel triangles.
FB_LARGE_SETS = ["camera.eye=[0,0,1.6]", "scene.polygon_pixels=5000",
                 "display.width=640", "display.height=512"]
#  160 nodes: configs/manna-160.toml on a ring around the viewer: the eye at
#     the centre of the built-in torus (R = 1, r = 0.35, about the up axis),
#     whose inner wall faces the eye in every horizontal direction, so 1, 2
#     and 4 channels (mono, stereo, look-around) each get the same load;
#     3-pixel triangles on 320x256 (the figure depends on the triangles per
#     node, not on the display size).
RING_SETS = ["scene.mesh=torus", "camera.eye=[0,0,0]", "camera.target=[0,0,-1]",
             "scene.polygon_pixels=3", "display.width=320", "display.height=256"]
OUTPUTS = {1: "mono", 2: "stereo", 4: "look-around"}


def _run(cfg, frames):
    return run(cfg, InprocTransport(), frames)


def measure_overall(frames: int = 2) -> dict:
    cfg = _cfg(str(_configs_dir() / "mono.toml"), MONO_SETS)
    stats, r = _run(cfg, frames)
    link = max(stats["links"], key=lambda l: l["utilization"])
    total = float(sum(stats["virtual_time_s"]))
    busy = link["utilization"] * total
    return {"polygons_per_s": stats["polygons_per_s"],
            "paramsets_per_link_s": stats["parameter_sets"] / busy if busy > 0 else 0.0,
            "link": link["name"], "bottleneck": stats["bottleneck"],
            "parameter_sets_per_frame": stats["parameter_sets"] / frames,
            "switches": stats["switches"], "fates": triangle_fates(r), "frames": frames}


def measure_visa(sets=(), config=None) -> dict:
    """The mono VISA alone on the default 15-pixel sphere (1280x1024)."""
    cfg = _cfg(config, list(sets))
    st, fields, gst, vr = render_once(cfg)
    t = st["visa_time_s"] - st["fcm_init_s"]
    v = cfg["visa"]
    t_pix = t - st["parameter_sets"] * float(v["t_triangle"]) - st["scanlines"] * float(v["t_scanline"])
    return {"polygons_per_s": st["parameter_sets"] / t if t > 0 else 0.0,
            "pixels_per_s": st["pixels_written"] / t_pix if t_pix > 0 else 0.0,
            "stall_s": st["fb_stall_s"], "stall_cycles": st["fb_stall_s"] / float(v["t_pixel"]),
            "visa_time_s": t, "fcm_init_s": st["fcm_init_s"], "stats": st, "cfg": cfg,
            "fields": fields}


def measure_rm(sets) -> dict:
    cfg = _cfg(None, list(sets))
    st, fields, gst, vr = render_once(cfg)
    ne = int(st["rm_entries_computed"])
    needed = lazy_rm_entries(st, st["coloured"])
    maps = 3 if st["coloured"] else 1
    return {"np": int(st["pixels_written"]), "ne": ne, "S": st["pixels_written"] / ne if ne else math.nan,
            "ne_lazy": needed, "S_lazy": st["pixels_written"] / needed if needed else math.nan,
            "rm_link_bytes": ne * RM_WORD + maps * RM_HEADER,
            # a sparse map travels as a presence bit per cell + the addressed entries
            "rm_link_bytes_lazy": needed * RM_WORD + maps * (RM_HEADER + math.ceil(
                int(cfg["visa"]["rm_size"]) ** 2 / 8)),
            "display": f"{cfg['display']['width']}x{cfg['display']['height']}"}


def measure_160(channels: int, frames: int = 2, sets=RING_SETS) -> dict:
    cfg = _cfg(str(_configs_dir() / "manna-160.toml"),
               list(sets) + [f"system.output={OUTPUTS[channels]}", f"system.channels={channels}"])
    stats, r = _run(cfg, frames)
    topo = r.topo
    return {"polygons_per_s": stats["polygons_per_s"], "bottleneck": stats["bottleneck"],
            "utilization": stats["utilization"], "switches": stats["switches"],
            "crossbars": len(topo.switches),
            "clusters": len(topo.switches) - (topo.ports - topo.nodes_per_cluster)
            if topo.nodes_per_cluster else 0,
            "nodes_per_cluster": topo.nodes_per_cluster, "describe": topo.describe(),
            "fates": triangle_fates(r),
            "per_channel": {c: v["parameter_sets"] for c, v in stats["per_frame"][-1]["channels"].items()}}


def _row(name, emulator, paper, unit, note=""):
    if emulator is not None:
        emulator = float(emulator) if not isinstance(emulator, int) else emulator
        if isinstance(emulator, float) and not math.isfinite(emulator):
            emulator = None                      # JSON has no NaN
    ratio = None
    if paper is not None and emulator is not None and paper != 0:
        ratio = emulator / paper
    return {"name": name, "emulator": emulator, "paper": paper, "ratio": ratio, "unit": unit, "note": note}


def paper_rows(progress: bool = False) -> list[dict]:
    """Every row of `study paper`, measured now by running the models."""
    bar = None
    if progress:
        bar = tqdm(total=9, desc="study paper", unit="run", leave=False)

    def tick(what):
        if bar is not None:
            bar.set_postfix_str(what)
            bar.update(1)

    rows = []
    # 1. overall throughput at 50 MB/s
    o = measure_overall()
    tick("overall")
    rows.append(_row("overall throughput, 8 MANNA nodes -> 1 VISA at 50 MB/s", o["polygons_per_s"],
                     PAPER_POLYGONS_PER_S, "polygons/s",
                     f"configs/mono.toml, sphere 14 px, {o['parameter_sets_per_frame']:.0f} parameter sets/frame, "
                     f"{o['frames']} frames, run --embedded path; bottleneck {o['bottleneck']}"))
    rows.append(_row("parameter sets MANNA transfers per second", o["paramsets_per_link_s"],
                     PAPER_PARAMSETS_PER_S, "parameter sets/s",
                     f"parameter sets / busy time of {o['link']} (96-byte parameter sets)"))
    # 2. VISA maximum
    v = measure_visa()
    tick("visa")
    rows.append(_row("VISA maximum, 15-pixel polygons", v["polygons_per_s"], PAPER_VISA_MAX, "polygons/s",
                     f"default sphere 15 px 1280x1024, {v['stats']['parameter_sets']} parameter sets / "
                     f"VISA time {v['visa_time_s'] * 1e3:.3f} ms (FCM init excluded)"))
    # 3. frame-buffer write bandwidth
    fb = measure_visa(FB_LARGE_SETS)
    fbp = measure_visa(FB_LARGE_SETS + ["visa.bank_sequence=plain"])
    vp = measure_visa(["visa.bank_sequence=plain"])
    tick("frame buffer")
    rows.append(_row("frame-buffer writes, even/odd interleave, large polygons", fb["pixels_per_s"],
                     PAPER_FB_PIXELS_PER_S, "pixels/s",
                     f"sphere filling 640x512 in ~5000-px triangles: {fb['stats']['pixels_written']} pixels / "
                     f"VISA time less triangle loads; stall {fb['stall_cycles']:.0f} cycles"))
    rows.append(_row("frame-buffer writes, plain A..H every line, large polygons", fbp["pixels_per_s"], None,
                     "pixels/s", f"stall {fbp['stall_cycles']:.0f} cycles of 20 ns"))
    rows.append(_row("15-px sphere pixel rate, even/odd", v["pixels_per_s"], None, "pixels/s",
                     f"bank/bus stall {v['stall_cycles']:.0f} cycles ({v['stall_s'] * 1e3:.3f} ms)"))
    rows.append(_row("15-px sphere pixel rate, plain A..H", vp["pixels_per_s"], None, "pixels/s",
                     f"bank/bus stall {vp['stall_cycles']:.0f} cycles ({vp['stall_s'] * 1e3:.3f} ms); "
                     f"VISA {vp['polygons_per_s'] / 1e6:.2f} M polygons/s"))
    rows.append(_row("15-px sphere extra stall cycles, plain vs even/odd",
                     int(round(vp["stall_cycles"] - v["stall_cycles"])), None, "cycles",
                     "20 ns pipeline cycles per frame lost to bank conflicts"))
    # 4. Z-filter initialisation (1280x1024, from the 15-px run)
    cfg = v["cfg"]
    fcm = v["fcm_init_s"]
    npix = int(cfg["display"]["width"]) * int(cfg["display"]["height"])
    preload = npix * float(cfg["visa"]["t_pixel"])
    rows.append(_row("Z-filter init per frame, 8-bit FCM, 1280x1024", fcm * 1e3, PAPER_FCM_INIT_S * 1e3, "ms",
                     f"{v['stats']['fcm_init_entries']} FCM entries (1/255 of the frame) at 20 ns"))
    rows.append(_row("preloading the 24-bit z-memory instead", preload * 1e3, None, "ms",
                     f"{npix} words at the same 20 ns write rate"))
    rows.append(_row("z-memory preload / FCM init", preload / fcm if fcm else math.nan, None, "x", ""))
    # 5. RM speed-up
    rs = measure_rm(RM_SMALL_SETS)
    tick("RM small")
    rl = measure_rm(RM_LARGE_SETS)
    tick("RM large")
    for m, paper, what in ((rs, PAPER_S_SMALL, "0.3 M"), (rl, PAPER_S_LARGE, "~4 M")):
        rows.append(_row(f"RM speed-up S = Np/NE, {what} shaded pixels", m["S"], paper, "",
                         f"Np = {m['np']} pixels shaded ({m['display']} sphere), NE = {m['ne']} entries computed"))
    for m, what in ((rs, "0.3 M"), (rl, "~4 M")):
        rows.append(_row(f"lazy RM: entries the frame addresses, {what} px", m["ne_lazy"], None, "entries",
                         f"of {m['ne']} in a full map: the cells the frame's {m['np']} pixels read "
                         f"(kernel rm_cells_addressed)"))
        rows.append(_row(f"lazy RM: S = Np/NE_addressed, {what} px", m["S_lazy"], None, "",
                         f"RM link traffic {m['rm_link_bytes_lazy']} instead of {m['rm_link_bytes']} bytes/frame "
                         f"(addressed entries only: a presence bit per cell + 2 B per entry)"))
    # 6. the 160-node machine
    runs = {}
    for c in (1, 2, 4):
        runs[c] = measure_160(c)
        tick(f"160 nodes, {c} VISA")
    t1 = runs[1]
    # The paper's wiring (sec. 2): 10 clusters, each a 16x16 crossbar joining
    # 10 computation units, its 6 free links to 6 more crossbars.  That holds
    # 10 x 10 = 100 nodes (the scan's "160" is most likely "100"); the
    # topology builder is run on exactly that description and counted.
    paper_topo = Topology.clustered(100, 4)
    n_top = len(paper_topo.switches) - 10
    rows.append(_row("paper's cluster layout: cluster crossbars", len(paper_topo.switches) - n_top,
                     PAPER_CLUSTERS, "crossbars",
                     f"{paper_topo.describe()}: 10 clusters of 10 nodes, each cluster's 6 free links "
                     f"to {n_top} joining crossbars"))
    rows.append(_row("paper's cluster layout: crossbars in all", len(paper_topo.switches),
                     PAPER_CROSSBARS, "crossbars",
                     "the paper's 10 + 6 crossbars hold 100 nodes at 10 per cluster, with 36 free "
                     "links on the joining crossbars for VISAs"))
    rows.append(_row("160 nodes as configured: cluster crossbars", t1["clusters"], None, "crossbars",
                     f"{t1['describe']} (160 nodes at 10 per cluster would fill every port of the "
                     f"joining crossbars, leaving none for a VISA: clusters grow to "
                     f"{t1['nodes_per_cluster']} nodes)"))
    rows.append(_row("160 nodes as configured: crossbars in all", t1["crossbars"], None, "crossbars",
                     "configs/manna-160.toml, the machine the 160-node runs below use"))
    for c in (1, 2, 4):
        m = runs[c]
        rows.append(_row(f"160 nodes -> {c} VISA ({OUTPUTS[c]}) aggregate", m["polygons_per_s"],
                         c * PAPER_POLYGONS_PER_S, "polygons/s",
                         f"torus ring around the eye, {sum(m['per_channel'].values())} parameter sets/frame "
                         f"({', '.join(str(x) for x in m['per_channel'].values())}); bottleneck "
                         f"{m['bottleneck']}, link {m['utilization']['link']:.0%}, "
                         f"manna {m['utilization']['manna']:.0%}"))
    # 7. model no more than a scene needs
    for c in (1, 4):
        m = runs[c]
        rows.append(_row(f"160 nodes -> {c} VISA: switches simulated", m["switches"]["simulated"], None,
                         "crossbars", f"of {m['switches']['total']} built: switches no route crosses are not simulated"))
    for label, f in (("mono run", o["fates"]), ("160 nodes -> 4 VISA", runs[4]["fates"])):
        rows.append(_row(f"{label}: triangles that never cross a link", f["never_sent"], None, "triangles",
                         f"of {f['triangles']}: culled in every channel {f['culled_everywhere']}, outside "
                         f"every channel {f['outside_everywhere']}, no pixel {f['empty']}"))
    if bar is not None:
        bar.close()
    return rows


def fmt_rate(y, _pos=None):
    """1.2 M, 520 K: a rate for tables and chart axes."""
    if y >= 1e6:
        return f"{y / 1e6:g} M"
    if y >= 1e3:
        return f"{y / 1e3:g} K"
    return f"{y:g}"


def _fmt_value(v, unit):
    if v is None:
        return ""
    if isinstance(v, float) and not math.isfinite(v):
        return "nan"
    if unit.endswith("/s") and abs(v) >= 1e3:
        return fmt_rate(float(f"{v:.4g}"))
    if isinstance(v, int) or float(v).is_integer():
        return f"{int(v)}"
    return f"{v:.4g}"


def format_table(rows: list[dict]) -> str:
    head = ["figure", "emulator", "paper", "ratio", "unit"]
    body = []
    for r in rows:
        body.append([r["name"], _fmt_value(r["emulator"], r["unit"]), _fmt_value(r["paper"], r["unit"]),
                     "" if r["ratio"] is None else f"{r['ratio']:.3f}", r["unit"]])
    w = [max(len(h), *(len(b[i]) for b in body)) for i, h in enumerate(head)]
    right = {1, 2, 3}
    fmt = lambda cells: "  ".join(c.rjust(w[i]) if i in right else c.ljust(w[i]) for i, c in enumerate(cells)).rstrip()
    lines = [fmt(head), fmt(["-" * x for x in w])] + [fmt(b) for b in body]
    return "\n".join(lines) + "\n\nnotes (row: how it was measured)\n" + "\n".join(
        f"  {i + 1:>2}. {r['note']}" for i, r in enumerate(rows) if r.get("note"))
