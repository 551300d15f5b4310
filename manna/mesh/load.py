"""Mesh files: ``load_mesh`` chooses the reader by the file's suffix.

Every malformed or unreadable file raises ``manna.errors.MeshError`` with
one line naming the file and the line (text) or element item (binary PLY).
"""
from __future__ import annotations

import re
from pathlib import Path

from ..errors import MeshError
from .mesh import Mesh, read_mesh_bytes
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
            raise MeshError(empty_message(path))
        return m
    raise MeshError(f"{path}: unsupported mesh format {path.suffix or '(no extension)'!r}"
                    " (expected .obj or .ply)")


def empty_message(path) -> str:
    return f"{path}: no triangles: an empty mesh has nothing to draw"


_OBJ_FACE = re.compile(rb"(?m)^[ \t]*f[ \t]")
_PLY_FACES = re.compile(rb"(?m)^element[ \t]+face[ \t]+(\d+)")


def check_not_empty(path) -> None:
    """MeshError (load_mesh's line) when the file plainly has no faces: an
    OBJ without an `f` statement, a PLY whose header declares no face
    element or 0 faces.  A quick scan, not a parse (the launcher checks
    before the ranks load the file; a file it passes may still fail
    there)."""
    path = Path(path)
    data = read_mesh_bytes(path)
    ext = path.suffix.lower()
    if ext == ".obj" and not _OBJ_FACE.search(data):
        raise MeshError(empty_message(path))
    if ext == ".ply":
        head = data[:data.find(b"end_header")] if b"end_header" in data else data[:65536]
        m = _PLY_FACES.search(head)
        if m is None or int(m.group(1)) == 0:
            raise MeshError(empty_message(path))
