"""Mesh files: ``load_mesh`` chooses the reader by the file's suffix.

Every malformed or unreadable file raises ``manna.errors.MeshError`` with
one line naming the file and the line (text) or element item (binary PLY).
"""
from __future__ import annotations

from pathlib import Path

from ..errors import MeshError
from .mesh import Mesh
from .obj import load_obj
from .ply import load_ply


def load_mesh(path) -> Mesh:
    """Load an .obj or .ply file (chosen by extension).  A file with no
    triangles is an input error: nothing of it could be drawn."""
    path = Path(path)
    ext = path.suffix.lower()
    if ext in (".obj", ".ply"):
        m = load_obj(path) if ext == ".obj" else load_ply(path)
        if m.n_faces == 0:
            raise MeshError(f"{path}: no triangles: an empty mesh has nothing to draw")
        return m
    raise MeshError(f"{path}: unsupported mesh format {path.suffix or '(no extension)'!r}"
                    " (expected .obj or .ply)")
