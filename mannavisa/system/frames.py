"""The per-frame stages every run shares, single-process (system.driver)
or distributed (system.run): the scene a run renders, its output images
and the composite images built from the channels."""
from __future__ import annotations

import numpy as np

from manna.channels import channel_names, channels
from manna.pipeline import RMCache
from manna.reflectance import Lighting
from manna.scene import calibration_camera, load_scene_mesh, model_at, why_little

#: a channel's frame with fewer pixels written than this fraction of the
#: display (and at least FEW_PIXELS_MIN) gets a warning saying why
FEW_PIXELS_FRACTION = 1e-3
FEW_PIXELS_MIN = 16
#: frames diagnosed per run at most (each projects the whole mesh again)
MAX_DIAGNOSES = 64


class RunScene:
    """What a run renders: the mesh, the output channels (mono, stereo,
    look-around) and each channel's eye-space lighting."""

    def __init__(self, cfg: dict, mesh=None):
        self.cfg = cfg
        if mesh is None:
            view0, proj0 = calibration_camera(cfg)
            mesh = load_scene_mesh(cfg, view0, proj0)
        self.mesh = mesh
        self.chans = channels(cfg)
        self.names = [c.name for c in self.chans]
        self.lightings = {c.name: Lighting(cfg, c.view) for c in self.chans}

    def model(self, f: int) -> np.ndarray:
        """The model matrix of frame f."""
        return model_at(self.cfg, f)

    def rm_caches(self) -> dict:
        """A reflectance-map cache per channel (maps recomputed only when
        the lights, material or view rotation change, or every frame)."""
        v, s = self.cfg["visa"], self.cfg["system"]
        return {c.name: RMCache(int(v["rm_size"]), bool(s["rm_every_frame"])) for c in self.chans}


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
        for ch in scene.chans:
            px = int(fr["channels"][ch.name].get("pixels_written", 0))
            if px >= few:
                continue
            if budget > 0:
                budget -= 1
                kind, text = why_little(scene.mesh, scene.model(f), ch.view, ch.proj, w, h)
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
