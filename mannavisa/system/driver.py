"""``mannavisa render`` (render(): the system model of system/model.py
timed as the VISA alone, system/alone.py) and the studies' single-process
frame driver (FrameDriver: per frame and view, MANNA geometry and setup
of the whole mesh -> parameter sets -> the view's VISA -> image, with the
options the studies need: a first views only, reflectance maps only
where the shading reads them, coverage masks).  Both share the scene and
output stages (system.frames)."""
from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from tqdm import tqdm

from manna.objects import parts_frame, pset_phases
from manna.pipeline import NodeOutput
from manna.reflectance import lazy_entries, reflectance_maps
from visa.renderer import PS, VisaRenderer
from visa.shading import METHODS

from ..output import write_png
from .frames import RunScene, image_name
from .model import VISA_ALONE, SystemModel
from .alone import STAT_KEYS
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
    clock_ps: tuple = (0, 0, 0)         # VISA clock at the frame's start, render end, frame end


class FrameDriver:
    """Renders frames of a config in one process.

    channels: how many of the config's channels to render (None: all).
    rm: "always" computes and loads each channel's reflectance maps
        whatever the shading method (what ``mannavisa render`` models),
        "if-used" only for methods whose kernel branch reads them.
    lazy: compute only the map cells a frame's triangles can address
        (None: visa.rm_lazy, for the reflectance-map method only).
    coverage: also return each frame's written-pixel mask and its z.
    shade: False for timing only (no colour, no reflectance maps: every
        count and virtual time is the same, the image is background).

    Reflectance maps follow the plan of manna.rmplan: the loads a frame
    needs before it starts (double-buffered, or frame 0's) are made at its
    start and not charged (the VISA wrote them while the previous frame
    was shown); loads between material batches (phases) and a phased
    frame's first loads are charged in VISA time, one entry per clock.
    """

    def __init__(self, cfg: dict, mesh=None, channels: int | None = None, rm: str = "always",
                 lazy: bool | None = None, coverage: bool = False, shade: bool = True):
        self.cfg = cfg
        method = METHODS[cfg["visa"]["shading"]]
        self.load_maps = shade and (rm == "always" or method.uses_rm)
        self.lazy = bool(cfg["visa"]["rm_lazy"] if lazy is None else lazy) and method.uses_rm and shade
        # a lazy map is computed (and loaded) every frame
        self.scene = RunScene(cfg, mesh, every_frame=True if self.lazy else None)
        self.mesh = self.scene.mesh
        self.chans = self.scene.chans[:channels]
        self.visas = {c.name: VisaRenderer(cfg, self.scene.lightings[c.name], shade) for c in self.chans}
        objs = self.scene.objects
        self.parts = [(i, objs.objects[i].mesh) for i in objs.order]
        self.coverage = coverage

    def frame(self, f: int) -> list[ChannelFrame]:
        fs = self.scene.state(f)
        return [self._channel(c, fs) for c in self.chans]

    def _channel(self, c, fs) -> ChannelFrame:
        t0 = time.perf_counter()
        objs = self.scene.objects
        ch, plan = fs.chan(c.name), fs.plans[c.name]
        vr = self.visas[c.name]
        vr.begin_frame()
        t_start = vr.t
        if objs.n_sets == 1:
            vr.set_lighting(ch.lightings[0])       # follows the camera (path)
        out, counts = parts_frame(self.parts, objs, self.cfg, ch, fs.models)
        phase = pset_phases(self.parts, objs, ch, counts)
        computed = 0
        loads = {"early": 0, "reload": 0, "all": 0}
        lazy_maps = {}
        if self.lazy:
            # lazy maps: only the cells this frame's triangles of each set
            # can address (the normals of what was set up), every frame
            sid_of = np.repeat(np.array([objs.set_of[i] for i, _ in self.parts], np.int64), counts)
            for sid in ch.slot:
                mask = lazy_entries(out.normals[sid_of == sid], vr.rm_size)
                lazy_maps[sid] = reflectance_maps(ch.lightings[sid], vr.rm_size, entries=mask)
                computed += int(mask.sum()) * lazy_maps[sid].shape[0]

        def load(ld, charge: bool):
            nonlocal computed
            if not self.load_maps:
                return
            if self.lazy:
                maps = lazy_maps[ld.set_id]
            else:
                maps, new = self.scene.maps(c.name, ld, fs.frame)
                computed += int(maps.size) if new else 0
            vr.load_rm(ld.slot, maps)
            loads["all"] += ld.k
            if charge:
                vr.t += int(maps.size) * vr.t_pix      # one RM word per clock
                vr.hold_input()                          # the input waits for the load
                loads["reload"] += ld.k if ld.phase > 0 else 0

        for ld in plan.early:
            load(ld, False)
        m = len(out.packed)
        cut = np.concatenate([[0], np.nonzero(np.diff(phase))[0] + 1, [m]]) if m else np.zeros(1, np.int64)
        starts = {int(phase[a]): (int(a), int(b)) for a, b in zip(cut[:-1], cut[1:])} if m else {}
        for p in range(plan.n_phases):
            for ld in plan.inframe:
                if ld.phase == p:
                    load(ld, True)
            if objs.n_sets > 1:
                for sid, slot in ch.slot.items():
                    if ch.phase[sid] == p:
                        vr.set_slot_lighting(slot, ch.lightings[sid])
            if p in starts:
                a, b = starts[p]
                if a == 0 and b == m:
                    vr.render(out.packed, out.side)
                else:
                    vr.render(out.packed[a:b], None if out.side is None else out.side[a:b])
        t_render = vr.t
        cov = depth = None
        if self.coverage:
            h, w = vr.height, vr.width
            cov = (vr.zf.fcm == vr.zf.fc).reshape(h, w).copy()
            depth = vr.zf.zmem.reshape(h, w).copy()
        vst = vr.end_frame()
        st = {k: out.stats.get(k, 0) for k in STAT_KEYS}
        st.update({k: v for k, v in out.stats.items()
                   if k not in st and isinstance(v, (int, float)) and not isinstance(v, bool)})
        st.update(vst)
        st["rm_entries_computed"] = computed
        st["rm_loads"] = loads["all"]
        st["rm_reloads"] = loads["reload"]
        st["rm_phases"] = plan.n_phases
        st["visa_time_s"] = (vr.t - t_start) * PS      # the clock runs on from frame to frame
        img = vr.image().copy()
        st["wall_s"] = time.perf_counter() - t0
        return ChannelFrame(c.name, img, st, out, cov, depth, (t_start, t_render, vr.t))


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
