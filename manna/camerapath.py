"""Camera paths: the camera of a frame from ``[[camera.keys]]``.

Each key gives a frame and eye, target, up.  Between two keys the eye
and the target each follow a cubic Hermite curve in the frame number
that passes through the keys: an inner key's velocity is the chord from
the key before it to the key after it, divided by their frame distance
(Catmull-Rom for unequally spaced keys), so the path has no kinks at the
keys; the first and the last key have velocity zero, so the camera
starts and stops smoothly.  ``up`` is interpolated linearly and
normalised (look_at makes it orthogonal to the view direction).  Before
the first key and after the last the camera holds still.  Without keys
the camera is the static ``[camera]`` eye, target, up.

The stereo eyes and the look-around channels are offsets from this one
camera (manna.channels), so they follow it.
"""
from __future__ import annotations

import numpy as np


def key_arrays(keys) -> tuple[np.ndarray, np.ndarray]:
    """([K] frames, [K, 3, 3] eye/target/up) of the config's keys."""
    frames = np.array([int(k["frame"]) for k in keys], np.float64)
    vals = np.array([[k["eye"], k["target"], k["up"]] for k in keys], np.float64).reshape(-1, 3, 3)
    return frames, vals


def interpolate(frames: np.ndarray, vals: np.ndarray, f) -> np.ndarray:
    """The keys' values at frame(s) f: (..., 3, 3) eye, target, up.
    frames strictly increasing (the config checks it)."""
    f = np.asarray(f, np.float64)
    k = len(frames)
    if k == 1:
        return np.broadcast_to(vals[0], f.shape + (3, 3)).copy()
    # velocity per key (per frame): zero at the ends, chords inside
    vel = np.zeros_like(vals)
    vel[1:-1] = (vals[2:] - vals[:-2]) / (frames[2:] - frames[:-2])[:, None, None]
    fc = np.clip(f, frames[0], frames[-1])
    i = np.clip(np.searchsorted(frames, fc, side="right") - 1, 0, k - 2)
    d = frames[i + 1] - frames[i]
    s = ((fc - frames[i]) / d)[..., None, None]
    s2, s3 = s * s, s * s * s
    h00, h10, h01, h11 = 2 * s3 - 3 * s2 + 1, s3 - 2 * s2 + s, -2 * s3 + 3 * s2, s3 - s2
    dd = d[..., None, None]
    out = h00 * vals[i] + h10 * dd * vel[i] + h01 * vals[i + 1] + h11 * dd * vel[i + 1]
    # up: linear, normalised
    lin = (1.0 - s[..., 0]) * vals[i, 2] + s[..., 0] * vals[i + 1, 2]
    n = np.linalg.norm(lin, axis=-1, keepdims=True)
    out[..., 2, :] = np.where(n > 0, lin / np.where(n > 0, n, 1.0), lin)
    return out


def camera_at(cfg: dict, frame: int):
    """(eye, target, up) of a frame: the camera path, or the static camera."""
    cam = cfg["camera"]
    keys = cam.get("keys") or []
    if not keys:
        return cam["eye"], cam["target"], cam["up"]
    frames, vals = key_arrays(keys)
    e, t, u = interpolate(frames, vals, float(frame))
    return e.tolist(), t.tolist(), u.tolist()
