"""``mannavisa render`` (render(): the system model of system/model.py
timed as the VISA alone, system/alone.py) and the studies' single-process
frame driver (FrameDriver: the same model, per frame and view, with the
options the studies need: the first views only, reflectance maps only
where the shading reads them, coverage masks)."""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
from tqdm import tqdm

from manna.pipeline import NodeOutput

from ..output import write_png
from .frames import image_name
from .model import VISA_ALONE, SystemModel
from .trace import trace_render_frame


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
    depth: np.ndarray | None = None     # (H, W) z-memory where covered (24-bit, smaller is nearer)
    clock_ps: tuple = (0, 0, 0, 0)      # VISA clock at the frame's start, render end, drained, frame end


class FrameDriver:
    """Renders frames of a config's views in one process: the system model
    timed as the VISA alone (model.VISA_ALONE, system/alone.py), one VISA
    per view (system.decomposition and system.setup do not apply: the
    studies look at a view's VISA).

    channels: how many of the config's views to render (None: all).
    rm: "always" computes and loads each view's reflectance maps
        whatever the shading method (what ``mannavisa render`` models),
        "if-used" only for methods whose kernel branch reads them
        (model.RM_MAPS).
    lazy: compute only the map cells a frame's triangles can address
        (None: visa.rm_lazy, for the reflectance-map method only).
    coverage: also return each frame's written-pixel mask and its z.
    shade: False for timing only (no colour, no reflectance maps: every
        count and virtual time is the same, the image is background).
    """

    def __init__(self, cfg: dict, mesh=None, channels: int | None = None, rm: str = "always",
                 lazy: bool | None = None, coverage: bool = False, shade: bool = True):
        cfg = {**cfg, "system": {**cfg["system"], "decomposition": "channels", "setup": "manna"}}
        self.cfg = cfg
        self.model = m = SystemModel(cfg, shade, mesh, timing=VISA_ALONE, rm_maps=rm, lazy=lazy)
        self.scene, self.mesh = m.scene, m.mesh
        self.chans = m.views[:channels]
        self.nodes = m.make_nodes()
        self._units = {c: m.make_visa(c, capture=coverage) for c in range(len(self.chans))}
        #: each view's VISA rendering processor (visa.renderer.FastVisa)
        self.visas = {m.names[c]: vn.r for c, vn in self._units.items()}
        self.coverage = coverage

    def frame(self, f: int) -> list[ChannelFrame]:
        rec, res = self.model.frame(f, self.nodes, self._units)
        out = []
        for c, ch in enumerate(self.chans):
            vn, u = self._units[c], res[c]
            cov = depth = None
            if self.coverage:
                h, w = vn.r.height, vn.r.width
                cov, depth = vn.written.reshape(h, w).copy(), vn.zmem.reshape(h, w).copy()
            img = rec.images[ch.name] if ch.name in rec.images else vn.r.image().copy()
            out.append(ChannelFrame(ch.name, img, u.stats, self.nodes[0].view_outs[c], cov, depth, u.clock_ps))
        return out


def render(cfg: dict, frames: int = 1, out_dir=None, progress=False, trace=None):
    """Render `frames` frames: the system model timed as the VISA alone
    (model.VISA_ALONE: system/alone.py), honouring system.setup and
    system.decomposition.  Returns (model, images, stats): images {view:
    last image}, stats one {unit: stats} per frame (a unit is named as its
    view under decomposition = channels, view.i otherwise).  Files (when
    out_dir): frame%04d.png for one view, else frame%04d-<view>.png.
    trace: a system.trace.Trace to fill with the traced frames."""
    model, images, per_frame = render_model(cfg, frames, out_dir, progress, trace)
    return model, images, [fr["channels"] for fr in per_frame]


def render_model(cfg: dict, frames: int = 1, out_dir=None, progress=False, trace=None):
    """render(), the per-frame records whole: (model, images, [{"channels":
    {unit: stats}, "triangles": {view: counts}}])."""
    model = SystemModel(cfg, frames=frames, timing=VISA_ALONE)
    nodes = model.make_nodes()
    visas = {c: model.make_visa(c) for c in range(len(model.units))}
    per_frame = []
    images = {}
    it = range(frames)
    if progress:
        it = tqdm(it, desc="render", unit="frame", leave=False)
    one = len(model.names) == 1
    for f in it:
        rec, res = model.frame(f, nodes, visas)
        for name, img in rec.images.items():
            images[name] = img
            if out_dir is not None:
                write_png(Path(out_dir) / image_name(f, None if one else name), img)
        if trace is not None and trace.traced(f):
            trace_render_frame(trace, f, [(model.unames[c], res[c].clock_ps, res[c].stats) for c in sorted(res)])
        per_frame.append(rec.stats)
    return model, images, per_frame


def render_frames(cfg: dict, frames: int = 1, out_dir=None, progress=False):
    """render(), as (images, stats, mesh)."""
    model, images, per_frame = render(cfg, frames, out_dir, progress)
    return images, per_frame, model.mesh
