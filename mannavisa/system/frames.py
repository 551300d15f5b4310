"""The per-frame stages every run shares, single-process (system.driver)
or distributed (system.run): the scene a run renders, its output images
and the composite images built from the channels."""
from __future__ import annotations

from pathlib import Path

import numpy as np
from PIL import Image

from manna.channels import channel_names, channels
from manna.objects import ChannelScene, Scene, build_scene
from manna.reflectance import Lighting, reflectance_maps
from manna.rmplan import RMPlanner
from manna.scene import calibration_camera, why_little

from ..output import write_apng

#: a channel's frame with fewer pixels written than this fraction of the
#: display (and at least FEW_PIXELS_MIN) gets a warning saying why
FEW_PIXELS_FRACTION = 1e-3
FEW_PIXELS_MIN = 16
#: frames diagnosed per run at most (each projects the whole mesh again)
MAX_DIAGNOSES = 64


class RunScene:
    """What a run renders: the objects (manna.objects.Scene), the output
    channels (mono, stereo, look-around) following the camera (path), and
    per frame and channel the eye-space lighting of every map set, the
    objects drawn and the reflectance-map plan (manna.rmplan)."""

    def __init__(self, cfg: dict, mesh=None, every_frame: bool | None = None):
        """mesh: a Scene, or the single-mesh form's mesh (None: load it);
        every_frame: count every map as new every frame (default
        system.rm_every_frame)."""
        self.cfg = cfg
        if isinstance(mesh, Scene):
            self.objects = mesh
        else:
            view0, proj0 = calibration_camera(cfg)
            self.objects = build_scene(cfg, view0, proj0, mesh)
        self.mesh = self.objects.mesh
        self.chans = channels(cfg)
        self.names = [c.name for c in self.chans]
        self.lightings = {c.name: Lighting(cfg, c.view) for c in self.chans}
        self.rm_size = int(cfg["visa"]["rm_size"])
        every = bool(cfg["system"]["rm_every_frame"]) if every_frame is None else every_frame
        self.planners = {n: RMPlanner(every) for n in self.names}
        self.every = every
        self._states: dict[int, "FrameState"] = {}
        self._memo: dict = {}                   # maps by key, shared by the channels
        self._have = {n: {} for n in self.names}  # per channel: key -> last frame used
        self.moving = bool(cfg["camera"].get("keys"))
        # one representative object per map set
        self.set_objects = [self.objects.objects[self.objects.set_of.index(s)]
                            for s in range(self.objects.n_sets)]

    def state(self, f: int) -> "FrameState":
        """Frame f: the objects' model matrices, each channel's ChannelScene
        (with its RM slots and phases) and the RM plans (manna.rmplan).
        Frames are planned in order (a plan depends on the slots earlier
        frames left); the last three are kept."""
        while f not in self._states:
            nxt = max(self._states, default=-1) + 1
            if f < nxt:
                raise ValueError(f"frame {f} is no longer held (frames are planned in order)")
            self._advance(nxt)
        return self._states[f]

    def plans(self, f: int) -> dict:
        """{channel: manna.rmplan.FramePlan} of frame f."""
        return self.state(f).plans

    def _advance(self, g: int):
        cfg = self.cfg
        chans = channels(cfg, g) if self.moving else self.chans
        models = self.objects.models(cfg, g)
        plans, out = {}, []
        for c in chans:
            lts = [Lighting(cfg, c.view, o.material, o.lights) for o in self.set_objects]
            drawn = self.objects.drawn(models, c.view, c.proj)
            sids = sorted({self.objects.set_of[i] for i in np.nonzero(drawn)[0]})
            sets = [(s, lts[s].key(), 3 if lts[s].coloured else 1) for s in sids]
            p = plans[c.name] = self.planners[c.name].plan(g, sets)
            out.append(ChannelScene(c.name, c.view, c.proj, lts, drawn, dict(p.slot), dict(p.phase),
                                    p.n_phases))
        self._states[g] = FrameState(g, models, out, plans)
        self._states = {k: v for k, v in self._states.items() if k >= g - 2}

    def maps(self, name: str, load, frame: int):
        """(maps, computed) of a planned load (manna.rmplan.Load) of channel
        `name` for frame `frame`: computed when this channel has not had
        them (same set, same lights in eye space) in the last two frames,
        or every frame with rm_every_frame."""
        lt = self.state(frame).chan(name).lightings[load.set_id]
        key = (lt.key(), frame if self.every else 0)
        have = self._have[name]
        computed = key not in have
        have[key] = frame
        for k in [k for k, fr in have.items() if fr < frame - 2]:
            del have[k]
        if key not in self._memo:
            self._memo = {k: v for k, v in self._memo.items()
                          if any(k in h for h in self._have.values())}
            self._memo[key] = reflectance_maps(lt, self.rm_size)
        return self._memo[key], computed


class FrameState:
    """One frame of a run: model matrices per object, ChannelScene per
    channel, the RM plans."""

    def __init__(self, frame, models, chans, plans):
        self.frame, self.models, self.chans, self.plans = frame, models, chans, plans

    def chan(self, name: str) -> ChannelScene:
        return next(c for c in self.chans if c.name == name)


def few_pixels(cfg: dict) -> int:
    """Below this many pixels written a channel's frame gets a warning."""
    d = cfg["display"]
    return max(FEW_PIXELS_MIN, int(FEW_PIXELS_FRACTION * int(d["width"]) * int(d["height"])))


def _hint(cfg: dict, kind: str) -> str:
    cam = cfg["camera"]
    fit = "; --set camera.fit=auto frames the scene"
    if kind == "behind":
        return f" (camera.near = {cam['near']:g}){fit}"
    if kind == "beyond":
        return f" (camera.far = {cam['far']:g}){fit}"
    if kind in ("outside", "small"):
        return fit
    return ""


def frame_warnings(scene: RunScene, per_frame: list[dict]) -> list[str]:
    """One line per channel and run of frames in a row that drew nothing
    or only a few pixels, saying why (manna.scene.why_little)."""
    cfg = scene.cfg
    few = few_pixels(cfg)
    w, h = int(cfg["display"]["width"]), int(cfg["display"]["height"])
    groups: list[list] = []          # [channel, kind, text, first, last, max pixels]
    last: dict = {}
    budget = MAX_DIAGNOSES
    for fr in per_frame:
        f = fr["frame"]
        for ch in (channels(cfg, f) if scene.moving else scene.chans):
            # the view's VISAs (several under tiles or depth: view.i)
            px = sum(int(st.get("pixels_written", 0)) for k, st in fr["channels"].items()
                     if k == ch.name or k.startswith(ch.name + "."))
            if px >= few:
                continue
            if budget > 0:
                budget -= 1
                kind, text = why_little(*scene.objects.posed(cfg, f), ch.view, ch.proj, w, h)
            else:
                kind, text = last.get(ch.name, (None, "", "not diagnosed (too many such frames)"))[1:3]
            g = last.get(ch.name)
            if g is not None and g[1] == kind and g[2] == text and g[4] == f - 1:
                g[4], g[5] = f, max(g[5], px)
            else:
                g = [ch.name, kind, text, f, f, px]
                groups.append(g)
                last[ch.name] = g
    out = []
    for name, kind, text, a, b, px in groups:
        when = f"frame {a}" if a == b else f"frames {a}-{b}"
        chan = f" ({name})" if len(scene.chans) > 1 else ""
        drawn = "nothing drawn" if px == 0 else f"only {px} pixels drawn"
        out.append(f"{when}{chan}: {drawn}: {text}{_hint(cfg, kind)}")
    return out


def image_name(f: int, channel: str | None = None) -> str:
    """frame%04d.png, or frame%04d-<channel>.png."""
    return f"frame{f:04d}.png" if channel is None else f"frame{f:04d}-{channel}.png"


def frame_files(cfg: dict) -> list[str]:
    """The image suffixes one frame of a run writes: each channel's, then
    the composite's (image_name(f, suffix))."""
    extra = {"stereo": ["anaglyph"], "look-around": ["panorama"]}.get(cfg["system"]["output"], [])
    return channel_names(cfg) + extra


def composite_planes(cfg: dict, names) -> dict:
    """{channel name: colour planes} a frame's composite image takes from
    each channel: the anaglyph's red from the left eye and green and blue
    from the right, every plane of every channel for the panorama, none
    for mono."""
    out = cfg["system"]["output"]
    if out == "stereo":
        return {"left": [0], "right": [1, 2]}
    if out == "look-around":
        return {n: [0, 1, 2] for n in names}
    return {}


def composite(cfg: dict, names, planes: dict):
    """The composite image of one frame from {name: {plane: (H, W)}}:
    ("anaglyph" | "panorama", image), or None for mono."""
    out = cfg["system"]["output"]
    if out not in ("stereo", "look-around"):
        return None
    h, w = int(cfg["display"]["height"]), int(cfg["display"]["width"])
    comp = np.empty((h, w * (len(names) if out == "look-around" else 1), 3), np.uint8)
    if out == "stereo":
        comp[..., 0] = planes["left"][0]
        comp[..., 1] = planes["right"][1]
        comp[..., 2] = planes["right"][2]
        return "anaglyph", comp
    for i, name in enumerate(names):
        for p in range(3):
            comp[:, i * w:(i + 1) * w, p] = planes[name][p]
    return "panorama", comp


def write_animations(cfg: dict, out_dir, frames: int, names, single: bool) -> list[str]:
    """--animate: each channel's frames (frame%04d[-<channel>].png in
    out_dir) as one animated PNG, animation-<channel>.png, and the
    composite (anaglyph, panorama) likewise, from its frame files or, where
    a run wrote none (render), composed from the channels'.  Returns the
    file names written."""
    out = Path(out_dir)

    def read(name, f):
        return np.asarray(Image.open(out / image_name(f, None if single else name)).convert("RGB"))

    written = []
    for name in names:
        fn = f"animation-{name}.png"
        write_apng(out / fn, [read(name, f) for f in range(frames)])
        written.append(fn)
    need = composite_planes(cfg, names)
    if need:
        imgs = []
        for f in range(frames):
            kind = "anaglyph" if cfg["system"]["output"] == "stereo" else "panorama"
            p = out / image_name(f, kind)
            if p.exists():
                imgs.append(np.asarray(Image.open(p).convert("RGB")))
                continue
            planes = {}
            for name, pl in need.items():
                img = read(name, f)
                planes[name] = {q: img[..., q] for q in pl}
            kind, comp = composite(cfg, names, planes)
            imgs.append(comp)
        fn = f"animation-{kind}.png"
        write_apng(out / fn, imgs)
        written.append(fn)
    return written
