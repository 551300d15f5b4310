"""stats.json: one schema for ``mannavisa render`` and ``mannavisa run``.

``render_stats`` makes the record of a single-process render (the VISA
renderers alone, fed as fast as they take parameter sets), ``run`` (
system.run.Run.stats) that of a distributed run (MANNA nodes, the crossbar
and the VISA in virtual time); ``complete`` adds what every output holds
(command, provenance, notes, warnings, totals, wall time); ``summary`` is
the table both commands print.  ``TOP_KEYS``, ``FRAME_KEYS``,
``CHANNEL_KEYS`` and ``PROVENANCE_KEYS`` document every key (docs/outputs.md is generated
from them; tests/test_docs.py holds the doc, the schema and what the
commands write together).
"""
from __future__ import annotations

from .provenance import provenance

#: version of the stats.json layout
SCHEMA_VERSION = 1

RENDER, RUN = "render", "run"

#: the parts of a frame's time, per_frame[].time_by_resource_s (named as
#: the bottlenecks): what the VISA that finished the frame last was doing
SPLIT_KEYS = ("manna", "link", "setup", "visa", "frame-buffer", "compositing")

#: stats.json "triangles": the geometry's counts per view, in this order
TRIANGLE_KEYS = ("object_culled", "triangles_in", "nonfinite", "culled", "outside", "clipped", "degenerate",
                 "empty", "parameter_sets")

#: key -> (type, meaning); "render:" / "run:" say where the two differ
TOP_KEYS: dict[str, tuple[str, str]] = {
    "schema": ("integer", f"layout version of this file ({SCHEMA_VERSION})"),
    "command": ("string", "`render` or `run`"),
    "model": ("string", "what was timed: `visa` (render: the VISA renderers alone, fed as fast as they "
                        "take parameter sets; no MANNA or network time) or `system` (run: MANNA nodes, "
                        "crossbar network and VISA in virtual time)"),
    "provenance": ("table", "where the output came from (below)"),
    "notes": ("array of strings", "remarks on the config: the camera the fit chose, a key that does not apply"),
    "warnings": ("array of strings", "frames that drew nothing or only a few pixels, and why "
                                     "(also printed on stderr)"),
    "frames": ("integer", "frames rendered"),
    "channels": ("array of strings", "the VISA channels: `mono`; `left`, `right`; `ch0`..`ch3`; with "
                                     "system.decomposition tiles or depth, each view's VISAs `mono.0`.. "
                                     "(`left.0`, `left.1`, `right.0`, `right.1`)"),
    "mesh": ("table", "`name`, `triangles`, `vertices` of the scene's mesh"),
    "triangles": ("table", "where the mesh's triangles went in MANNA's geometry, per view (each view once, "
                           "whatever its VISAs), summed over the frames: `{view: {key: count}}` with "
                           "`object_culled` (objects culled as a whole by their bounding sphere, never "
                           "processed), `triangles_in`, `nonfinite`, `culled` (back faces), `outside` (the "
                           "view), `clipped` (cut by the view's planes into pieces), `degenerate`, `empty` "
                           "and `parameter_sets` (what was set up and sent)"),
    "virtual_time_s": ("array of floats", "modeled time of each frame, s (render: the slowest channel's "
                                          "VISA time; run: the latest of MANNA, network and VISA)"),
    "frames_per_s": ("float", "frames / total virtual time (0 when no time passed)"),
    "polygons_per_s": ("float", "parameter sets into the VISAs / total virtual time, all channels together"),
    "parameter_sets": ("integer", "parameter sets rendered, all frames and channels"),
    "parameter_set_bytes": ("integer", "bytes per parameter set on the link, with any extension record"),
    "pixels_written": ("integer", "pixels written into the frame buffers, all frames and channels"),
    "bottleneck": ("string", "the busiest resource: `link`, `manna`, `setup`, `compositing`, `visa`, "
                             "`frame-buffer` (the VISA "
                             "stalls on the banks more than half its busy time), `texture` (the VISA "
                             "waits for its texture memory more than half its busy time: the texture "
                             "unit is its limiting stage), or `none` (no work); "
                             "render models only `visa`, `frame-buffer` and `texture`"),
    "utilization": ("table", "`link`, `visa`, `manna`, `setup`, `compositing`: busy fraction of the "
                             "busiest of each (null where not modeled: render's `link` and `manna`; "
                             "`setup` without system.setup = dedicated; `compositing` without "
                             "system.decomposition = depth)"),
    "links": ("array of tables", "per directed crossbar link: `name`, `bytes`, `utilization` (render: empty)"),
    "visa": ("array of tables", "per channel: `channel`, `busy` and `fb_stall` as fractions of the run's time"),
    "manna": ("array of tables", "per MANNA node: `node`, `busy` fraction (render: empty)"),
    "architecture": ("table or null", "run: the system options (docs/architectures.md) and what they "
                                      "did: `setup` (`manna` or `dedicated`), `setup_sets_per_s` and "
                                      "`setup_busy` (per VISA; null with manna), `link_bytes_per_triangle` "
                                      "(parameter sets, or vertex and triangle records), `decomposition`, "
                                      "`views`, `visas_per_view`, `polygons` (parameter sets MANNA made, "
                                      "each view's once; polygons_per_s counts these), `overlap` (sets into "
                                      "the VISAs / polygons: tiles send a triangle to every region it "
                                      "overlaps), `compositing_links` (depth: `name`, `bytes`, "
                                      "`utilization` of each VISA's pixels to its view's first); render: null"),
    "wire_bytes": ("integer or null", "bytes of the envelopes that carried the run between OS processes "
                                      "(not modeled traffic; render: null)"),
    "switches": ("table or null", "`topology` built (`single` or `clustered`; `auto` picks single while "
                                  "nodes + VISA fit one 16-port crossbar), `total` crossbars, `simulated`: "
                                  "those on a used route (render: null)"),
    "startup_rm_entries": ("integer or null", "reflectance-map entries computed before the first frame "
                                              "(run; render computes them inside frames: null)"),
    "rm_entries_computed": ("integer", "reflectance-map entries computed during the frames"),
    "per_frame": ("array of tables", "one record per frame (the keys of `per_frame[]` below), with "
                                     "`channels` (per channel name, the keys of `per_frame[].channels.NAME`)"),
    "totals": ("table", "sum over frames and channels of every number in `per_frame[].channels`"),
    "wall_time_s": ("float", "wall-clock time of the command's frames, s"),
    "processes": ("integer", "OS processes of the run (render: 1)"),
}

#: per_frame[]: key -> (commands, meaning)
FRAME_KEYS: dict[str, tuple[str, str]] = {
    "frame": ("both", "frame number, from 0"),
    "virtual_time_s": ("both", "modeled time of the frame, s (as `virtual_time_s` above)"),
    "parameter_sets": ("both", "parameter sets into the VISAs in the frame, all channels"),
    "rm_entries": ("both", "reflectance-map entries computed in the frame (run: sent by the MANNA nodes)"),
    "rm_loads": ("both", "reflectance maps loaded into VISA RM slots, all channels (one per map set under "
                         "white light, three under coloured light; frame 0's first loads included; "
                         "manna.rmplan); run: the maps loaded during the frame, a double-buffered next "
                         "frame's included; render: the maps the frame uses that were loaded for it"),
    "link_bytes": ("both", "run: bytes the MANNA nodes sent on the crossbar links in the frame (parameter "
                           "sets and RM blocks); render: null (no link modeled)"),
    "bottleneck": ("both", "the frame's busiest resource (as `bottleneck` above, of the frame alone)"),
    "time_by_resource_s": ("both", "where the frame's time went, s: the keys of "
                                   "`per_frame[].time_by_resource_s`"),
    "channels": ("both", "per channel name: the keys of `per_frame[].channels.NAME`"),
}

PROVENANCE_KEYS: dict[str, tuple[str, str]] = {
    "mannavisa": ("string", "the emulator's version (`mannavisa --version`)"),
    "commit": ("string or null", "git commit of the code, when it runs from a git checkout"),
    "modified": ("boolean or null", "the checkout's tracked files differ from that commit"),
    "config_file": ("string or null", "the CONFIG argument"),
    "overrides": ("array of strings", "the --set overrides, as given"),
    "config": ("table", "the resolved config: every key, the framed camera included (config.toml holds "
                        "the same as TOML)"),
}

#: per_frame[].time_by_resource_s: key -> meaning (they sum to the frame's virtual_time_s)
TIME_BY_RESOURCE: dict[str, str] = {
    "manna": "the VISA that finished last waited for a batch MANNA was still computing, and the time "
             "after it finished while a MANNA node still computed (render: 0)",
    "link": "it waited for a batch on its way over the links, and the time after it finished while a "
            "link was still busy (render: 0)",
    "setup": "it waited for a batch in its dedicated setup processor (system.setup = dedicated; else 0)",
    "visa": "it rendered, loaded RM maps or initialised the FCM (its busy time less the bank stalls)",
    "frame-buffer": "it stalled on the frame-buffer banks",
    "compositing": "after it finished, the depth compositing still ran (system.decomposition = depth; "
                   "else 0)",
}
assert tuple(TIME_BY_RESOURCE) == SPLIT_KEYS

#: per_frame[].channels.NAME: key -> (commands, meaning)
CHANNEL_KEYS: dict[str, tuple[str, str]] = {
    "triangles_in": ("render", "triangles of the mesh that entered MANNA's geometry"),
    "nonfinite": ("render", "triangles dropped: a coordinate is not finite after transform"),
    "culled": ("render", "triangles dropped by the back-face test"),
    "outside": ("render", "triangles dropped: all three vertices outside one frustum plane"),
    "clipped": ("render", "triangles cut by the frustum (their pieces go on)"),
    "degenerate": ("render", "triangles of zero or negative area after snapping to 1/256 pixel"),
    "empty": ("render", "triangles covering no pixel centre (not sent)"),
    "saturated": ("render", "parameter-set fields clamped to their register width"),
    "normal_rescaled": ("render", "parameter sets whose normal planes were scaled by a power of two "
                                  "to fit their registers"),
    "gouraud_flat": ("render", "gouraud: slivers shaded flat (their lightness planes overflow)"),
    "subdiv_faces_in": ("render", "dirty-phong: faces before subdivision"),
    "subdiv_faces_out": ("render", "dirty-phong: faces after subdivision"),
    "subdiv_levels": ("render", "dirty-phong: subdivision levels used"),
    "subdiv_new_vertices": ("render", "dirty-phong: vertices added"),
    "subdiv_capped": ("render", "dirty-phong: 1 when the subdivision hit its level or face cap"),
    "subdiv_extra_polygons": ("render", "dirty-phong: faces added by subdivision"),
    "subdiv_extra_parameter_sets": ("render", "dirty-phong: parameter sets added by subdivision"),
    "subdiv_extra_link_bytes": ("render", "dirty-phong: link bytes of those parameter sets"),
    "ext_bytes": ("render", "fast-phong, polar-angle: bytes of the extension records"),
    "ext_record_bytes": ("render", "fast-phong, polar-angle: bytes per extension record"),
    "fast_phong_saturated": ("render", "fast-phong: Taylor coefficients clamped"),
    "fast_phong_fallback": ("render", "fast-phong: triangles shaded by the fallback"),
    "fast_phong_degenerate": ("render", "fast-phong: triangles with a degenerate coefficient fit"),
    "polar_flat": ("render", "polar-angle: slivers shaded flat at their mean angles"),
    "polar_pole_fixes": ("render", "polar-angle: vertices at a pole given the mean azimuth"),
    "polar_wrapped": ("render", "polar-angle: triangles whose azimuths wrap round"),
    "polar_zero_normals": ("render", "polar-angle: zero-length normals"),
    "parameter_sets": ("both", "parameter sets the VISA rendered"),
    "scanlines": ("both", "scanlines the scanline initializer produced"),
    "pixels_generated": ("both", "pixels the pixel coordinate calculator produced"),
    "pixels_written": ("both", "pixels that passed the Z-filter into the frame buffer"),
    "pixels_hidden": ("both", "pixels the Z-filter rejected"),
    "z_comparisons": ("both", "z comparisons made (frame counter equal to the pixel's FCM entry)"),
    "z_comparisons_skipped": ("both", "z writes without a comparison (stale z, sec. 5)"),
    "fb_stall_s": ("both", "time the pipeline waited for a frame-buffer bank, s"),
    "fcm_init_entries": ("both", "frame counter memory entries re-initialised after the frame"),
    "fcm_init_s": ("both", "time of that re-initialisation, s"),
    "pipeline_drain_s": ("both", "time the 20-stage RGB pipeline took to drain at the frame's end, s"),
    "rm_entries_loaded": ("both", "reflectance-map entries loaded into the VISA"),
    "rm_cells_addressed": ("both", "distinct reflectance-map cells the pixels addressed"),
    "texels_fetched": ("both", "texels the texture unit read (nearest 1, bilinear 4, bump 4 more per "
                               "textured visible pixel; visa.texture)"),
    "texture_stall_s": ("both", "time the pipeline waited for the texture memory (a pixel's fetches "
                                "longer than visa.t_pixel), s"),
    "rm_entries_computed": ("render", "reflectance-map entries computed for the frame"),
    "rm_loads": ("both", "reflectance maps loaded into the channel's RM slots (see `per_frame[].rm_loads`)"),
    "rm_reloads": ("both", "of those, maps loaded between material phases (a frame drawing more maps "
                           "than the 8 slots hold; manna.rmplan)"),
    "rm_phases": ("both", "material phases of the frame: 1, or more when its maps exceed the 8 RM slots"),
    "pixels_screened": ("both", "pixels a transparent triangle's screen-door mask removed (visa.screendoor; "
                                "also counted in `pixels_hidden`)"),
    "visa_time_s": ("render", "the VISA's time for the frame, s"),
    "wall_s": ("render", "wall-clock time of the channel's frame, s"),
    "end_s": ("run", "virtual time the VISA finished the frame, s"),
    "busy_s": ("run", "virtual time the VISA was busy in the frame, s"),
}


def totals(per_frame: list[dict]) -> dict:
    """Sum over frames and channels of every number of the channel stats."""
    tot: dict = {}
    for fr in per_frame:
        for st in fr["channels"].values():
            for k, v in st.items():
                if isinstance(v, (int, float)) and not isinstance(v, bool):
                    tot[k] = tot.get(k, 0) + v
    return tot


def bottleneck(cand: dict, visa: list[dict], work: bool) -> str:
    """The busiest of the modeled resources (ties: link first); the VISA
    counts as frame-buffer-bound when it stalls on the banks more than half
    its busy time; `none` for a run with no work."""
    if not work:
        return "none"
    have = {k: v for k, v in cand.items() if v is not None}
    bott = max(have, key=lambda k: (have[k], k == "link"))
    if bott == "visa":
        worst = max(visa, key=lambda v: v["busy"])
        if worst["fb_stall"] > 0.5 * worst["busy"]:
            bott = "frame-buffer"
        elif worst.get("texture_stall", 0.0) > 0.5 * worst["busy"]:
            bott = "texture"
    return bott


def render_stats(cfg: dict, names: list[str], per_channel_frames: list[dict], mesh,
                 record_bytes: int, triangles: dict | None = None) -> dict:
    """The stats of a single-process render: per_channel_frames is one
    {channel: stats} per frame (system.driver); triangles: {view: counts}
    summed over the frames (default: each channel's own, a channel being a
    view)."""
    per_frame, times = [], []
    busy = {n: 0.0 for n in names}
    stall = {n: 0.0 for n in names}
    for f, fst in enumerate(per_channel_frames):
        t = max((st["visa_time_s"] for st in fst.values()), default=0.0)
        last = max(fst.values(), key=lambda st: st["visa_time_s"], default={})
        fb = min(last.get("fb_stall_s", 0.0), t)
        times.append(t)
        for n, st in fst.items():
            busy[n] += st["visa_time_s"]
            stall[n] += st["fb_stall_s"]
        n = int(sum(st["parameter_sets"] for st in fst.values()))
        fv = [{"busy": st["visa_time_s"] / t if t else 0.0, "fb_stall": st["fb_stall_s"] / t if t else 0.0,
               "texture_stall": st["texture_stall_s"] / t if t else 0.0}
              for st in fst.values()]
        per_frame.append({"frame": f, "virtual_time_s": t, "parameter_sets": n,
                          "rm_entries": int(sum(st["rm_entries_computed"] for st in fst.values())),
                          "rm_loads": int(sum(st["rm_loads"] for st in fst.values())),
                          "link_bytes": None,
                          "bottleneck": bottleneck({"link": None, "visa": max((v["busy"] for v in fv), default=0.0),
                                                    "manna": None}, fv, n > 0),
                          "time_by_resource_s": {"manna": 0.0, "link": 0.0, "setup": 0.0,
                                                 "visa": t - fb, "frame-buffer": fb,
                                                 "compositing": 0.0},
                          "channels": fst})
    total = float(sum(times))
    psets = int(sum(fr["parameter_sets"] for fr in per_frame))
    visa = [{"channel": n, "busy": busy[n] / total if total else 0.0,
             "fb_stall": stall[n] / total if total else 0.0} for n in names]
    cand = {"link": None, "visa": max((v["busy"] for v in visa), default=0.0), "manna": None,
            "setup": None, "compositing": None}
    tri = triangles if triangles is not None else \
        {n: {k: int(sum(fst[n].get(k, 0) for fst in per_channel_frames)) for k in TRIANGLE_KEYS} for n in names}
    return {
        "frames": len(per_frame),
        "virtual_time_s": times,
        "triangles": tri,
        "polygons_per_s": psets / total if total > 0 else 0.0,
        "parameter_sets": psets,
        "parameter_set_bytes": int(record_bytes),
        "bottleneck": bottleneck(cand, visa, psets > 0),
        "utilization": cand,
        "links": [],
        "visa": visa,
        "manna": [],
        "architecture": None,
        "wire_bytes": None,
        "switches": None,
        "startup_rm_entries": None,
        "rm_entries_computed": int(sum(fr["rm_entries"] for fr in per_frame)),
        "per_frame": per_frame,
    }


def complete(stats: dict, command: str, cfg: dict, mesh, names: list[str], config_file=None,
             overrides=(), notes=(), warnings=(), wall: float = 0.0, processes: int = 1) -> dict:
    """stats.json: the command's stats with the keys every output has, in
    the documented order (TOP_KEYS)."""
    total = float(sum(stats["virtual_time_s"]))
    tot = totals(stats["per_frame"])
    extra = {
        "schema": SCHEMA_VERSION,
        "command": command,
        "model": "visa" if command == RENDER else "system",
        "provenance": provenance(cfg, config_file, overrides),
        "notes": list(notes),
        "warnings": list(warnings),
        "channels": list(names),
        "mesh": {"name": mesh.name, "triangles": int(len(mesh.faces)), "vertices": int(len(mesh.positions))},
        "frames_per_s": stats["frames"] / total if total > 0 else 0.0,
        "pixels_written": int(tot.get("pixels_written", 0)),
        "totals": tot,
        "wall_time_s": float(wall),
        "processes": int(processes),
    }
    merged = {**stats, **extra}
    return {k: merged[k] for k in TOP_KEYS}


def _rate(x: float) -> str:
    return f"{x / 1e6:.2f} M" if x >= 1e6 else f"{x / 1e3:.1f} K"


def _triangle_rows(stats: dict) -> list[tuple[str, str]]:
    """Where the triangles went, per view and frame (the mean when there
    are several): the mesh's, culled by object and by back face, outside
    the view, clipped, and the parameter sets sent."""
    tri = stats.get("triangles") or {}
    if not tri:
        return []
    n = len(tri) * max(stats["frames"], 1)
    t = {k: sum(v.get(k, 0) for v in tri.values()) / n for k in TRIANGLE_KEYS}

    def c(x):
        return f"{x:,.0f}" if float(x).is_integer() else f"{x:,.1f}"
    what = "  (mean per view and frame)" if n > 1 else ""
    parts = [f"{c(t['object_culled'] + t['triangles_in'])} in"]
    parts += [f"{c(t[k])} {w}" for k, w in (("object_culled", "object-culled"), ("culled", "back-face culled"),
                                           ("outside", "outside the view"), ("nonfinite", "non-finite"),
                                           ("degenerate", "degenerate"), ("empty", "empty"))
              if t[k] or k in ("culled", "outside")]
    parts.append(f"{c(t['clipped'])} clipped")
    return [("triangles", f"{', '.join(parts)} -> {c(t['parameter_sets'])} parameter sets sent{what}")]


def summary(stats: dict, out, files: list[str]) -> str:
    """The table `render` and `run` print, then the output path."""
    vt = sum(stats["virtual_time_s"])
    wall = stats["wall_time_s"]
    u = stats["utilization"]
    render = stats["command"] == RENDER
    idle = stats["bottleneck"] == "none"     # nothing rendered: no rate, no resource busy
    alone = "  (the VISA alone: render times no MANNA or network)" if render else ""
    arch = stats.get("architecture") or {}
    if arch.get("setup") == "dedicated":     # vertex and index records, not parameter sets
        per = arch.get("link_bytes_per_triangle")
        size = ("link bytes/triangle", "-" if per is None else f"{per:.1f}  (vertex and index records to the "
                                                                 "setup processor)")
    else:
        size = ("parameter set", f"{stats['parameter_set_bytes']} bytes each")
    rows = [
        ("frames", f"{stats['frames']}" + (f" x {len(stats['channels'])} channels"
                                           if len(stats["channels"]) > 1 else "")),
        ("virtual time", f"{vt * 1e3:.3f} ms" + alone),
        ("wall time", f"{wall:.3f} s  (wall/virtual {wall / vt:.2f})" if vt > 0 else f"{wall:.3f} s"),
        *([] if idle else [
            ("frames/s", f"{stats['frames_per_s']:.1f}  (virtual)"),
            ("polygons/s", _rate(stats["polygons_per_s"]) + ("  (all channels)" if len(stats["channels"]) > 1
                                                             else ""))]),
        *_triangle_rows(stats),
        size,
        ("pixels written", f"{stats['pixels_written']}"),
        ("bottleneck", stats["bottleneck"] + ("  (no parameter set was rendered)"
                                              if stats["bottleneck"] == "none" else "")),
    ]
    if not render and not idle:   # render: the slowest channel is busy all its frame by construction
        rows.append(("utilisation", "  ".join(f"{k} {v:.1%}" for k, v in u.items() if v is not None)))
    busy_links = [l for l in stats["links"] if l["utilization"] > 0]
    if busy_links and not idle:
        ranked = sorted(busy_links, key=lambda l: -l["utilization"])
        top = [l for l in ranked if l["utilization"] >= 0.9] or ranked[:3]   # every saturated link
        rows.append(("busiest links", ", ".join(f"{l['name']} {l['utilization']:.1%}" for l in top)))
    w = max(len(k) for k, _ in rows)
    lines = [f"  {k:<{w}}  {v}" for k, v in rows]
    shown = files if len(files) <= 4 else files[:2] + ["...", files[-1]]
    lines.append(f"-> {out}/  ({len(files)} files: {', '.join(shown)})")
    return "\n".join(lines)
