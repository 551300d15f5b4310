"""The single-mesh form of the scene, per frame: the ``[scene]`` section's
mesh (a file or a built-in shape) and its model matrix (``scene.transform``,
then the spin of ``scene.spin_deg_per_frame`` about the camera's up axis).
Several objects: manna.objects."""
from __future__ import annotations

import numpy as np

from .camera import look_at, perspective, rotation_about
from .camerapath import camera_at
from .mesh.load import load_mesh
from .mesh.shapes import BUILTIN_SCENES, make_builtin


def calibration_camera(cfg: dict):
    """(view, projection) of the configured camera, before any stereo or
    look-around offset: what built-in scenes are sized for."""
    cam, d = cfg["camera"], cfg["display"]
    return (look_at(*camera_at(cfg, 0)),
            perspective(cam["fov_y"], d["width"] / d["height"], cam["near"], cam["far"]))


def load_scene_mesh(cfg: dict, view: np.ndarray, proj: np.ndarray):
    """The scene's mesh (file or built-in), in model coordinates."""
    sc_cfg = cfg["scene"]
    name = sc_cfg["mesh"]
    base = base_model(cfg)
    if name in BUILTIN_SCENES:
        return make_builtin(name, polygon_pixels=float(sc_cfg["polygon_pixels"]), view=view,
                            proj=proj, width=cfg["display"]["width"],
                            height=cfg["display"]["height"], model=base)
    return load_mesh(name)


def base_model(cfg: dict) -> np.ndarray:
    """scene.transform (identity when not set)."""
    t = cfg["scene"].get("transform")
    return np.eye(4) if t is None else np.asarray(t, np.float64)


def model_at(cfg: dict, frame: int) -> np.ndarray:
    """The model matrix of a frame: the base, then the spin about camera.up."""
    spin = float(cfg["scene"]["spin_deg_per_frame"])
    m = base_model(cfg)
    if spin:
        m = rotation_about(cfg["camera"]["up"], spin * frame) @ m
    return m
