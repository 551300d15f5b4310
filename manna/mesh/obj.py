"""Wavefront OBJ reader: v, vt, vn, f (every index form); polygons are fanned.
Texture coordinates (vt u [v [w]]) are kept per face corner when every
corner of the file's faces names one (Mesh.uv).

Errors: ``MeshError`` naming the file and the line.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from ..errors import MeshError
from .mesh import MAX_VERTICES, Mesh, fan_triangles, finish_mesh, read_mesh_bytes

#: statements of the OBJ spec that carry nothing a triangle renderer needs
_OBJ_IGNORED = frozenset(
    "o g s usemtl mtllib l p vp cstype deg bmat step curv curv2 surf parm trim "
    "hole scrv sp end con mg bevel c_interp d_interp lod usemap maplib "
    "shadow_obj trace_obj ctech stech call csh".split())


def _obj_lines(text: str):
    """Lines and their 1-based numbers, joining backslash continuations."""
    lines = text.split("\n")
    if "\\\n" not in text and "\\\r\n" not in text:
        return lines, range(1, len(lines) + 1)
    out, nums = [], []
    buf, first = None, 0
    for ln, line in enumerate(lines, 1):
        s = line.rstrip("\r")
        cont = s.endswith("\\")
        if cont:
            s = s[:-1] + " "
        if buf is None:
            buf, first = s, ln
        else:
            buf += s
        if not cont:
            out.append(buf)
            nums.append(first)
            buf = None
    if buf is not None:
        out.append(buf)
        nums.append(first)
    return out, nums


def _obj_ints(path, tokens, corner_line, what):
    try:
        return np.array(list(map(int, tokens)), dtype=np.int64)
    except (ValueError, OverflowError):
        pass
    for k, t in enumerate(tokens):  # slow path: find the culprit
        try:
            v = int(t)
            if abs(v) >= 2**62:
                raise OverflowError
        except (ValueError, OverflowError):
            raise MeshError(f"{path}:{corner_line[k]}: bad {what} index {t!r} in face") from None
    raise MeshError(f"{path}: bad {what} index in face")  # unreachable


def _obj_floats(path, tokens, line_of_row, ncol, what):
    try:
        a = np.array(tokens, dtype=np.float64).reshape(-1, ncol)
    except (ValueError, OverflowError):
        for k, t in enumerate(tokens):
            try:
                float(t)
            except (ValueError, OverflowError):
                raise MeshError(f"{path}:{line_of_row[k // ncol]}: bad number {t!r} in {what}") from None
        raise MeshError(f"{path}: bad number in {what}")  # unreachable
    fin = np.isfinite(a).all(axis=1)
    if not fin.all():
        r = int(np.argmin(fin))
        raise MeshError(f"{path}:{line_of_row[r]}: non-finite value in {what}")
    return a


#: what an index counts: (one, many)
_COUNTED = {"vertex": ("vertex", "vertices"), "texture": ("texture coordinate", "texture coordinates"),
            "normal": ("normal", "normals")}


def _count(n: int, what: str) -> str:
    """'1 vertex', '2 vertices', '0 normals'."""
    one, many = _COUNTED.get(what, (what, what + "s"))
    return f"{n} {one if n == 1 else many}"


def _obj_resolve(path, idx, count_here, total, corner_line, what):
    """1-based / negative OBJ indices -> 0-based; errors name the line."""
    out = np.where(idx > 0, idx - 1, count_here + idx)
    bad = (idx == 0) | (out < 0) | (out >= total)
    if bad.any():
        k = int(np.argmax(bad))
        if idx[k] == 0:
            msg = f"{what} index 0 in face (OBJ indices start at 1)"
        elif idx[k] < 0:
            msg = f"{what} index {idx[k]} out of range ({_count(int(count_here[k]), what)} defined before it)"
        else:
            msg = f"{what} index {idx[k]} out of range ({_count(int(total), what)} in the file)"
        raise MeshError(f"{path}:{corner_line[k]}: {msg}")
    return out


def load_obj(path) -> Mesh:
    """Wavefront OBJ: v, vn, f (all index forms); polygons are fanned."""
    path = Path(path)
    text = read_mesh_bytes(path).decode("latin-1")
    if text.startswith("\xef\xbb\xbf"):  # UTF-8 byte order mark
        text = text[3:]
    lines, numbers = _obj_lines(text)

    vtok, vline = [], []
    ntok, nline = [], []
    tline, ttok = [], []
    ftok, fcount, fline = [], [], []
    slashed = False
    # tight loop: per-face bookkeeping is only the line number; the counts
    # of v/vn/vt before a face (for negative indices) come from searchsorted
    for ln, line in zip(numbers, lines):
        if "#" in line:
            line = line[:line.index("#")]
        parts = line.split()
        if not parts:
            continue
        key = parts[0]
        if key == "f":
            if len(parts) < 4:
                raise MeshError(f"{path}:{ln}: face with {len(parts) - 1} vertices (need at least 3)")
            ftok += parts[1:]
            fcount.append(len(parts))
            fline.append(ln)
            if not slashed and "/" in line:
                slashed = True
        elif key == "v":
            if len(parts) < 4:
                raise MeshError(f"{path}:{ln}: vertex needs 3 coordinates, got {len(parts) - 1}")
            vtok += parts[1:4]
            vline.append(ln)
        elif key == "vn":
            if len(parts) < 4:
                raise MeshError(f"{path}:{ln}: normal needs 3 coordinates, got {len(parts) - 1}")
            ntok += parts[1:4]
            nline.append(ln)
        elif key == "vt":
            if len(parts) < 2:
                raise MeshError(f"{path}:{ln}: texture coordinate needs at least u, got none")
            ttok += [parts[1], parts[2] if len(parts) > 2 else "0"]
            tline.append(ln)
        elif key not in _OBJ_IGNORED:
            shown = key if len(key) <= 20 else key[:20] + "..."
            raise MeshError(f"{path}:{ln}: unknown OBJ statement {shown!r}")

    name = path.stem
    nv, nvn, nvt = len(vline), len(nline), len(tline)
    if nv > MAX_VERTICES:
        raise MeshError(f"{path}: too many vertices ({nv})")
    positions = _obj_floats(path, vtok, vline, 3, "vertex")
    normals = _obj_floats(path, ntok, nline, 3, "normal") if nvn else np.zeros((0, 3))
    if not fcount:
        return Mesh.empty(name)
    counts = np.array(fcount, dtype=np.int64) - 1
    fline_a = np.array(fline, dtype=np.int64)
    corner_line = np.repeat(fline_a, counts)

    def before(kind_lines, sel=slice(None)):  # statements of a kind before each corner
        return np.searchsorted(np.asarray(kind_lines, np.int64), corner_line[sel])

    if slashed:
        split = [t.split("/") for t in ftok]
        for k, s in enumerate(split):
            if len(s) > 3 or s[0] == "":
                raise MeshError(f"{path}:{corner_line[k]}: bad face vertex {ftok[k]!r}")
        vi = _obj_ints(path, [s[0] for s in split], corner_line, "vertex")
        has_vt = np.array([len(s) > 1 and s[1] != "" for s in split])
        has_vn = np.array([len(s) > 2 and s[2] != "" for s in split])
    else:
        vi = _obj_ints(path, ftok, corner_line, "vertex")
        has_vt = has_vn = None
    neg = vi < 0
    vcount = before(vline) if neg.any() else np.full(len(vi), nv)
    vidx = _obj_resolve(path, vi, vcount, nv, corner_line, "vertex")

    corner_uv = None
    if has_vt is not None and has_vt.any():
        sel = np.flatnonzero(has_vt)
        ti = _obj_ints(path, [split[k][1] for k in sel], corner_line[sel], "texture")
        ti = _obj_resolve(path, ti, before(tline, sel), nvt, corner_line[sel], "texture")
        if len(sel) == len(vidx):
            corner_uv = _obj_floats(path, ttok, tline, 2, "texture coordinate")[ti]
    nidx = None
    if has_vn is not None and has_vn.any():
        sel = np.flatnonzero(has_vn)
        ni = _obj_ints(path, [split[k][2] for k in sel], corner_line[sel], "normal")
        ni = _obj_resolve(path, ni, before(nline, sel), nvn, corner_line[sel], "normal")
        if len(sel) == len(vidx):
            nidx = ni

    tri, _ = fan_triangles(counts)
    uv = None if corner_uv is None else corner_uv[tri]
    if nidx is None:  # some corner lacks a normal: compute them all
        return finish_mesh(name, positions, vidx[tri].astype(np.int32), uv=uv)
    # de-index: each distinct (position, normal) pair is one output vertex
    key = vidx * nvn + nidx
    uniq, inv = np.unique(key, return_inverse=True)
    if len(uniq) > MAX_VERTICES:
        raise MeshError(f"{path}: too many vertices ({len(uniq)})")
    inv = inv.reshape(-1)
    return finish_mesh(name, positions[uniq // nvn], inv[tri].astype(np.int32),
                   normals[uniq % nvn], uv)
