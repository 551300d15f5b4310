"""The public test meshes the tests use, from tests/data/ (origin and
licence: tests/data/README.md).  A mesh stored gzip-compressed (the
Stanford bunny: 2.4 MB of OBJ text, 0.8 MB as .obj.gz) is unpacked once
into the system's temporary directory, under a name holding its SHA-256,
so every test (and every pytest worker) reads the same bytes."""
from __future__ import annotations

import gzip
import hashlib
import os
import tempfile
from pathlib import Path

DATA = Path(__file__).resolve().parent / "data"
#: name -> (triangles, vertices) the loader makes of each file
MESHES = {"teapot.obj": (6320, 3644), "stanford-bunny.obj": (69451, 35947),
          "spot.obj": (5856, 2930), "suzanne.obj": (968, None)}


def mesh_file(name: str) -> Path:
    """Path of the test mesh `name` (e.g. "teapot.obj"), as an .obj file."""
    p = DATA / name
    if p.is_file():
        return p
    gz = DATA / (name + ".gz")
    if not gz.is_file():
        raise FileNotFoundError(f"{name}: not in tests/data (see tests/data/README.md)")
    packed = gz.read_bytes()
    out = Path(tempfile.gettempdir()) / f"mannavisa-tests-{hashlib.sha256(packed).hexdigest()[:16]}" / name
    if not out.is_file():
        out.parent.mkdir(parents=True, exist_ok=True)
        tmp = out.with_name(f".{name}.{os.getpid()}.tmp")
        tmp.write_bytes(gzip.decompress(packed))
        os.replace(tmp, out)          # atomic: a concurrent worker sees all or nothing
    return out
