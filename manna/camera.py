"""Camera matrices, exactly OpenGL's ``gluLookAt`` and ``gluPerspective``.

Right-handed world; the eye looks down -z in eye space; NDC depth in
[-1, 1] maps to window depth [0, 1].  Matrices act on column vectors
(``clip = P @ V @ M @ [x y z 1]``), stored row-major as numpy arrays.
"""
from __future__ import annotations

import math

import numpy as np


def look_at(eye, target, up) -> np.ndarray:
    """The view matrix of gluLookAt(eye, target, up)."""
    eye = np.asarray(eye, dtype=np.float64)
    f = np.asarray(target, dtype=np.float64) - eye
    nf = np.linalg.norm(f)
    if not nf > 0.0:
        raise ValueError("camera.eye and camera.target coincide")
    f /= nf
    u = np.asarray(up, dtype=np.float64)
    s = np.cross(f, u)
    ns = np.linalg.norm(s)
    if not ns > 1e-12:
        raise ValueError("camera.up is parallel to the viewing direction")
    s /= ns
    u = np.cross(s, f)
    m = np.eye(4)
    m[0, :3] = s
    m[1, :3] = u
    m[2, :3] = -f
    m[:3, 3] = -m[:3, :3] @ eye
    return m


def perspective(fov_y_deg: float, aspect: float, near: float, far: float) -> np.ndarray:
    """The projection matrix of gluPerspective (fov_y vertical, degrees)."""
    f = 1.0 / math.tan(math.radians(fov_y_deg) / 2.0)
    m = np.zeros((4, 4))
    m[0, 0] = f / aspect
    m[1, 1] = f
    m[2, 2] = (far + near) / (near - far)
    m[2, 3] = 2.0 * far * near / (near - far)
    m[3, 2] = -1.0
    return m


def frustum(left: float, right: float, bottom: float, top: float,
            near: float, far: float) -> np.ndarray:
    """glFrustum: an asymmetric perspective frustum (stereo, look-around)."""
    m = np.zeros((4, 4))
    m[0, 0] = 2.0 * near / (right - left)
    m[0, 2] = (right + left) / (right - left)
    m[1, 1] = 2.0 * near / (top - bottom)
    m[1, 2] = (top + bottom) / (top - bottom)
    m[2, 2] = (far + near) / (near - far)
    m[2, 3] = 2.0 * far * near / (near - far)
    m[3, 2] = -1.0
    return m


def rotation_about(axis, angle_deg: float) -> np.ndarray:
    """4x4 rotation by angle_deg about a unit axis through the origin."""
    a = np.asarray(axis, dtype=np.float64)
    a = a / np.linalg.norm(a)
    c, s = math.cos(math.radians(angle_deg)), math.sin(math.radians(angle_deg))
    x, y, z = a
    r = np.array([
        [c + x * x * (1 - c), x * y * (1 - c) - z * s, x * z * (1 - c) + y * s],
        [y * x * (1 - c) + z * s, c + y * y * (1 - c), y * z * (1 - c) - x * s],
        [z * x * (1 - c) - y * s, z * y * (1 - c) + x * s, c + z * z * (1 - c)],
    ])
    m = np.eye(4)
    m[:3, :3] = r
    return m


def window_coords(clip: np.ndarray, width: int, height: int) -> np.ndarray:
    """Clip-space (..., 4) -> window (x right, y DOWN from the top row, depth 0..1, 1/w).

    OpenGL's window y points up with row 0 at the bottom; images are
    stored top row first, so y_down = height - y_gl.
    """
    w = clip[..., 3]
    inv_w = 1.0 / w
    ndc = clip[..., :3] * inv_w[..., None]
    out = np.empty(clip.shape[:-1] + (4,))
    out[..., 0] = (ndc[..., 0] + 1.0) * 0.5 * width
    out[..., 1] = (1.0 - ndc[..., 1]) * 0.5 * height
    out[..., 2] = (ndc[..., 2] + 1.0) * 0.5
    out[..., 3] = inv_w
    return out


#: framing: the scene fills this fraction of the view's half width and
#: half height (a 5 % border each side)
FIT_FILL = 0.9


def fit_view(points, direction, up, fov_y_deg: float, aspect: float, fill: float = FIT_FILL):
    """Place a camera looking along `direction` so that every point is in
    view: the scene's extent fills `fill` of the tighter of the two half
    angles of a gluPerspective(fov_y, aspect) frustum.

    Returns (eye, target, nearest, farthest): target is the middle of the
    points' extent in the view's own axes, eye = target - distance *
    direction, nearest / farthest the depths (along the view direction)
    of the nearest and farthest point.  None when there is nothing to
    frame (no finite points, or all of them in one spot).
    """
    p = np.asarray(points, np.float64).reshape(-1, 3)
    p = p[np.isfinite(p).all(axis=1)]
    if not len(p):
        return None
    f = np.asarray(direction, np.float64)
    f = f / np.linalg.norm(f)
    s = np.cross(f, np.asarray(up, np.float64))
    s /= np.linalg.norm(s)
    u = np.cross(s, f)
    basis = np.stack([s, u, f])               # rows: right, up, forward
    q = p @ basis.T                            # the points in the view's axes
    lo, hi = q.min(axis=0), q.max(axis=0)
    mid = 0.5 * lo + 0.5 * hi                  # no overflow for huge extents
    half = 0.5 * hi - 0.5 * lo
    radius = float(np.max(half))
    if not (radius > 0.0 and math.isfinite(radius)):
        return None
    q = q - mid
    ty = fill * math.tan(math.radians(fov_y_deg) / 2.0)
    tx = ty * aspect
    # a point at (x, y, z) is in view from distance d when |x| <= tx (d + z)
    # and |y| <= ty (d + z); the nearest point keeps a tenth of the extent
    need = np.maximum(np.abs(q[:, 0]) / tx, np.abs(q[:, 1]) / ty) - q[:, 2]
    d = max(float(need.max()), 0.1 * radius - float(q[:, 2].min()))
    target = mid @ basis
    eye = target - d * f
    return eye, target, d + float(q[:, 2].min()), d + float(q[:, 2].max())
