"""Viewing transformations per output channel (mono, stereo, look-around).

Stereo: parallel eye axes, offset by +-eye_separation/2 along the camera's
right vector, with asymmetric frusta whose planes meet at the convergence
distance (zero parallax there).  Look-around: 2..4 channels with adjacent
frusta, each turned about the camera's up axis by one channel width.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .camera import frustum, look_at, perspective, rotation_about
from .camerapath import camera_at


@dataclass
class Channel:
    name: str
    view: np.ndarray
    proj: np.ndarray


def channel_names(cfg: dict) -> list[str]:
    out, n = cfg["system"]["output"], int(cfg["system"]["channels"])
    if out == "mono":
        return ["mono"]
    if out == "stereo":
        return ["left", "right"]
    return [f"ch{i}" for i in range(n)]


def channels(cfg: dict, frame: int = 0) -> list[Channel]:
    """The channels of a frame; they follow the camera (path) of that frame."""
    cam, disp = cfg["camera"], cfg["display"]
    aspect = disp["width"] / disp["height"]
    view = look_at(*camera_at(cfg, frame))
    near, far, fov = cam["near"], cam["far"], cam["fov_y"]
    out = cfg["system"]["output"]
    names = channel_names(cfg)
    if out == "mono":
        return [Channel("mono", view, perspective(fov, aspect, near, far))]
    if out == "stereo":
        st = cfg["stereo"]
        half = st["eye_separation"] / 2.0
        top = near * math.tan(math.radians(fov) / 2.0)
        a = aspect * top
        shift = half * near / st["convergence"]
        res = []
        for name, sgn in (("left", -1.0), ("right", 1.0)):
            # moving the eye by sgn*half along +x of eye space = translating
            # the world by -sgn*half
            t = np.eye(4)
            t[0, 3] = -sgn * half
            res.append(Channel(name, t @ view,
                               frustum(-a - sgn * shift, a - sgn * shift, -top, top, near, far)))
        return res
    n = len(names)
    fx_deg = cfg["look_around"]["fov_x_deg"]
    if fx_deg <= 0.0:
        fx_deg = math.degrees(2.0 * math.atan(aspect * math.tan(math.radians(fov) / 2.0)))
    proj = perspective(fov, aspect, near, far)
    res = []
    for i, name in enumerate(names):
        theta = ((n - 1) / 2.0 - i) * fx_deg      # leftmost channel turned most to the left
        res.append(Channel(name, rotation_about([0.0, 1.0, 0.0], -theta) @ view, proj))
    return res
