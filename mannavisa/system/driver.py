"""The single-process frame driver: scene -> MANNA geometry and setup of
the whole mesh -> parameter sets -> VISA rendering processor -> image,
frame by frame, every channel in turn.  ``mannavisa render`` and the
studies run frames through it; the distributed run (system.run) shares
its scene and output stages (system.frames)."""
from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from tqdm import tqdm

from manna.pipeline import NodeOutput, node_frame
from manna.reflectance import lazy_entries, reflectance_maps
from visa.renderer import PS, VisaRenderer
from visa.shading import METHODS

from ..output import write_png
from .frames import RunScene, image_name
from .trace import trace_render_frame

#: geometry stats every frame record starts with, in this order
STAT_KEYS = ("triangles_in", "culled", "outside", "clipped", "nonfinite", "degenerate", "empty",
             "saturated", "parameter_sets")


@dataclass
class ChannelFrame:
    """One channel's frame: the image shown, its stats (geometry, VISA,
    reflectance maps, wall time), MANNA's output and, when asked for, the
    pixels the frame wrote."""
    name: str
    image: np.ndarray                  # (H, W, 3) uint8
    stats: dict
    out: NodeOutput
    coverage: np.ndarray | None = None  # (H, W) bool
    clock_ps: tuple = (0, 0, 0)         # VISA clock at the frame's start, render end, frame end


class FrameDriver:
    """Renders frames of a config in one process.

    channels: how many of the config's channels to render (None: all).
    rm: "always" computes and loads each channel's reflectance maps
        whatever the shading method (what ``mannavisa render`` models),
        "if-used" only for methods whose kernel branch reads them.
    lazy: compute only the map cells a frame's triangles can address
        (None: visa.rm_lazy, for the reflectance-map method only).
    coverage: also return each frame's written-pixel mask.
    shade: False for timing only (no colour, no reflectance maps: every
        count and virtual time is the same, the image is background).
    """

    def __init__(self, cfg: dict, mesh=None, channels: int | None = None, rm: str = "always",
                 lazy: bool | None = None, coverage: bool = False, shade: bool = True):
        self.cfg = cfg
        self.scene = RunScene(cfg, mesh)
        self.mesh = self.scene.mesh
        self.chans = self.scene.chans[:channels]
        self.visas = {c.name: VisaRenderer(cfg, self.scene.lightings[c.name], shade) for c in self.chans}
        self.rmc = self.scene.rm_caches()
        method = METHODS[cfg["visa"]["shading"]]
        self.load_maps = shade and (rm == "always" or method.uses_rm)
        self.lazy = bool(cfg["visa"]["rm_lazy"] if lazy is None else lazy) and method.uses_rm and shade
        self.coverage = coverage

    def frame(self, f: int) -> list[ChannelFrame]:
        model = self.scene.model(f)
        return [self._channel(c, model) for c in self.chans]

    def _channel(self, c, model) -> ChannelFrame:
        t0 = time.perf_counter()
        lt = self.scene.lightings[c.name]
        vr = self.visas[c.name]
        vr.begin_frame()
        t_start = vr.t
        out = node_frame(self.mesh, self.cfg, lt, model, c.view, c.proj)
        computed = 0
        if self.lazy:
            # lazy map: only the cells this frame's triangles can address
            # (the normals of what was set up), computed every frame
            mask = lazy_entries(out.normals, vr.rm_size)
            maps = reflectance_maps(lt, vr.rm_size, entries=mask)
            computed = int(mask.sum()) * maps.shape[0]
            vr.load_rm(0, maps)
        elif self.load_maps:
            maps, computed = self.rmc[c.name].update(lt)
            if computed:
                vr.load_rm(0, maps)
        vr.render(out.packed, out.side)
        t_render = vr.t
        cov = None
        if self.coverage:
            h, w = vr.height, vr.width
            cov = (vr.zf.fcm == vr.zf.fc).reshape(h, w).copy()
        vst = vr.end_frame()
        st = {k: out.stats.get(k, 0) for k in STAT_KEYS}
        st.update({k: v for k, v in out.stats.items()
                   if k not in st and isinstance(v, (int, float)) and not isinstance(v, bool)})
        st.update(vst)
        st["rm_entries_computed"] = computed
        st["visa_time_s"] = (vr.t - t_start) * PS      # the clock runs on from frame to frame
        img = vr.image().copy()
        st["wall_s"] = time.perf_counter() - t0
        return ChannelFrame(c.name, img, st, out, cov, (t_start, t_render, vr.t))


def render(cfg: dict, frames: int = 1, out_dir=None, progress=False, trace=None):
    """Render `frames` frames of every channel; returns (driver, images,
    stats): images {channel: last image}, stats one {channel: stats} per
    frame.  Files (when out_dir): frame%04d.png for one channel, else
    frame%04d-<channel>.png.  trace: a system.trace.Trace to fill with the
    traced frames."""
    drv = FrameDriver(cfg)
    per_frame = []
    images = {}
    it = range(frames)
    if progress:
        it = tqdm(it, desc="render", unit="frame", leave=False)
    one = len(drv.chans) == 1
    for f in it:
        fst = {}
        cfs = drv.frame(f)
        for cf in cfs:
            fst[cf.name] = cf.stats
            images[cf.name] = cf.image
            if out_dir is not None:
                write_png(Path(out_dir) / image_name(f, None if one else cf.name), cf.image)
        if trace is not None and trace.traced(f):
            trace_render_frame(trace, f, [(cf.name, cf.clock_ps, cf.stats) for cf in cfs])
        per_frame.append(fst)
    return drv, images, per_frame


def render_frames(cfg: dict, frames: int = 1, out_dir=None, progress=False):
    """render(), as (images, stats, mesh)."""
    drv, images, per_frame = render(cfg, frames, out_dir, progress)
    return images, per_frame, drv.mesh
