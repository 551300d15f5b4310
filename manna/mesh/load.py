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
    """MeshError (load_mesh's line) when the file has no triangles, found
    cheaply: a file that plainly has faces (an OBJ `f` statement, a PLY
    header declaring face elements) is not loaded here; one that may have
    none is, and only its emptiness is reported (another fault of the
    file is left to whoever loads it: the ranks of a run)."""
    path = Path(path)
    data = read_mesh_bytes(path)
    ext = path.suffix.lower()
    if ext == ".obj" and _OBJ_FACE.search(data):
        return
    if ext == ".ply":
        head = data[:data.find(b"end_header")] if b"end_header" in data else data[:65536]
        m = _PLY_FACES.search(head)
        if m is not None and int(m.group(1)) > 0:
            return
    if ext not in (".obj", ".ply"):
        return
    try:
        load_mesh(path)
    except MeshError as e:
        if str(e) == empty_message(path):
            raise
