"""Triangle meshes: the Mesh, vertex normals, and what the file readers share.

A ``Mesh`` is de-indexed: one normal per vertex, faces index both arrays.
Counter-clockwise faces (seen from outside) are front faces.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import MeshError

_DEFAULT_NORMAL = np.array([0.0, 0.0, 1.0])
#: faces index with int32, so more vertices than this cannot be represented
MAX_VERTICES = 2**31 - 1


@dataclass
class Mesh:
    positions: np.ndarray  # (V, 3) float64
    normals: np.ndarray    # (V, 3) float64, unit length
    faces: np.ndarray      # (F, 3) int32, counter-clockwise = front
    name: str
    #: texture coordinates per face corner (F, 3, 2) float64 (u, v; OBJ's
    #: convention, (0, 0) the image's lower-left), or None: kept per corner
    #: so that reading them changes neither the vertices nor the normals
    uv: np.ndarray | None = None

    def __post_init__(self):
        self.positions = np.ascontiguousarray(self.positions, dtype=np.float64).reshape(-1, 3)
        self.normals = np.ascontiguousarray(self.normals, dtype=np.float64).reshape(-1, 3)
        self.faces = np.ascontiguousarray(self.faces, dtype=np.int32).reshape(-1, 3)
        if self.uv is not None:
            self.uv = np.ascontiguousarray(self.uv, dtype=np.float64).reshape(-1, 3, 2)

    @classmethod
    def empty(cls, name: str) -> "Mesh":
        z = np.zeros((0, 3))
        return cls(z, z.copy(), np.zeros((0, 3), np.int32), name)

    @property
    def n_vertices(self) -> int:
        return len(self.positions)

    @property
    def n_faces(self) -> int:
        return len(self.faces)

    def transformed(self, m) -> "Mesh":
        """The mesh under the 4x4 matrix m (normals by the inverse transpose).

        A mirroring matrix (det < 0) would turn front faces clockwise, so
        the winding is flipped to keep counter-clockwise = front.
        """
        m = np.asarray(m, dtype=np.float64)
        if m.shape != (4, 4):
            raise ValueError("transform must be a 4x4 matrix")
        p = self.positions @ m[:3, :3].T + m[:3, 3]
        w = self.positions @ m[3, :3] + m[3, 3]
        if not np.all(w == 1.0):
            p = p / w[:, None]
        a = m[:3, :3]
        n = self.normals @ np.linalg.inv(a)  # == (inv(a).T @ n.T).T
        faces = self.faces.copy()
        uv = self.uv
        if np.linalg.det(a) < 0:
            faces = faces[:, ::-1].copy()
            uv = None if uv is None else uv[:, ::-1].copy()
        return Mesh(p, _unit_or_default(n), faces, self.name, uv)


# --------------------------------------------------------------------------
# normals and fans


def _unit_or_default(n: np.ndarray, fallback: np.ndarray | None = None) -> np.ndarray:
    """Normalise rows; zero-length rows take the fallback row, else (0,0,1)."""
    n = np.array(n, dtype=np.float64, copy=True)
    big = np.abs(n).max(axis=1) if len(n) else np.zeros(0)
    bad = ~((big > 0) & np.isfinite(big))
    n[~bad] /= big[~bad, None]  # pre-scale: no overflow/underflow in the norm
    n[~bad] /= np.linalg.norm(n[~bad], axis=1)[:, None]
    if bad.any():
        if fallback is not None:
            n[bad] = fallback[bad]
        else:
            n[bad] = _DEFAULT_NORMAL
    return n


def vertex_normals(positions: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Area-weighted vertex normals: sum of face cross products, normalised."""
    positions = np.asarray(positions, dtype=np.float64)
    nv = len(positions)
    if nv:  # normals are scale-invariant; scaling avoids overflow in the cross products
        big = np.abs(positions).max()
        if big > 0 and np.isfinite(big):
            positions = positions / big
    acc = np.zeros((nv, 3))
    if len(faces):
        f = np.asarray(faces, dtype=np.int64)
        p0, p1, p2 = positions[f[:, 0]], positions[f[:, 1]], positions[f[:, 2]]
        c = np.cross(p1 - p0, p2 - p0)
        idx = f.ravel()
        for k in range(3):
            acc[:, k] = np.bincount(idx, weights=np.repeat(c[:, k], 3), minlength=nv)
    return _unit_or_default(acc)


def fan_triangles(counts: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Fan triangles (v0, vi, vi+1) of polygons with the given corner counts.

    Returns (tri, poly): corner indices (T, 3) into the flat corner array
    and, per triangle, the polygon it came from.
    """
    counts = np.asarray(counts, dtype=np.int64)
    start = np.concatenate(([0], np.cumsum(counts)[:-1]))
    ntri = counts - 2
    poly = np.repeat(np.arange(len(counts)), ntri)
    tri_start = np.concatenate(([0], np.cumsum(ntri)[:-1]))
    i = np.arange(len(poly)) - tri_start[poly] + 1
    s = start[poly]
    return np.stack([s, s + i, s + i + 1], axis=1), poly


def finish_mesh(name, positions, faces, file_normals=None, uv=None):
    """The Mesh a reader returns: the file's normals where they are usable,
    area-weighted vertex normals elsewhere (and for files without any);
    uv: texture coordinates per face corner, or None."""
    if len(faces) == 0:
        return Mesh.empty(name)
    computed = vertex_normals(positions, faces)
    if file_normals is None:
        normals = computed
    else:
        normals = _unit_or_default(file_normals, computed)
    return Mesh(positions, normals, faces, name, uv)


def read_mesh_bytes(path: Path) -> bytes:
    """The file's bytes, or a MeshError naming it."""
    try:
        return path.read_bytes()
    except OSError as e:
        raise MeshError(f"{path}: cannot read: {e.strerror or e}") from None
