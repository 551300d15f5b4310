"""The per-frame stages every run shares, single-process (system.driver)
or distributed (system.run): the scene a run renders, its output images
and the composite images built from the channels."""
from __future__ import annotations

import numpy as np

from manna.channels import channel_names, channels
from manna.pipeline import RMCache
from manna.reflectance import Lighting
from manna.scene import calibration_camera, load_scene_mesh, model_at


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
