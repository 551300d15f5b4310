"""Stanford PLY reader: ascii, binary little and big endian; polygons are fanned.

Errors: ``MeshError`` naming the file and the line (ascii, header) or the
element item (binary).
"""
from __future__ import annotations

import re
import struct
from pathlib import Path

import numpy as np

from ..errors import MeshError
from .mesh import MAX_VERTICES, Mesh, fan_triangles, finish_mesh, read_mesh_bytes

_PLY_TYPES = {
    "char": "i1", "int8": "i1", "uchar": "u1", "uint8": "u1",
    "short": "i2", "int16": "i2", "ushort": "u2", "uint16": "u2",
    "int": "i4", "int32": "i4", "uint": "u4", "uint32": "u4",
    "float": "f4", "float32": "f4", "double": "f8", "float64": "f8",
}
_STRUCT = {"i1": "b", "u1": "B", "i2": "h", "u2": "H", "i4": "i", "u4": "I", "f4": "f", "f8": "d"}
_PLY_FORMATS = {"ascii": None, "binary_little_endian": "<", "binary_big_endian": ">"}
_END_HEADER = re.compile(rb"(?:^|\n)end_header[ \t]*(?:\r?\n|\Z)")


class _Prop:
    __slots__ = ("name", "type", "count_type")

    def __init__(self, name, type_, count_type=None):
        self.name, self.type, self.count_type = name, type_, count_type

    @property
    def is_list(self):
        return self.count_type is not None


class _Elem:
    __slots__ = ("name", "count", "props", "line")

    def __init__(self, name, count, line):
        self.name, self.count, self.props, self.line = name, count, [], line

    def prop(self, name):
        for p in self.props:
            if p.name == name:
                return p
        return None

    def min_size(self):  # bytes of one binary item whose lists are all empty
        return sum(np.dtype(p.count_type if p.is_list else p.type).itemsize for p in self.props)


def _ply_header(path, data):
    if not (data.startswith(b"ply\n") or data.startswith(b"ply\r\n") or data == b"ply"):
        raise MeshError(f"{path}:1: not a PLY file (first line must be 'ply')")
    m = _END_HEADER.search(data)
    if m is None:
        raise MeshError(f"{path}: PLY header has no 'end_header' line")
    header = data[:m.end()].decode("latin-1").split("\n")
    fmt = None
    elems: list[_Elem] = []
    nlines = 0
    for ln, line in enumerate(header, 1):
        nlines = ln
        parts = line.split()
        if ln == 1 or not parts:
            continue
        key = parts[0]
        if key in ("comment", "obj_info"):
            continue
        if key == "end_header":
            break
        if key == "format":
            if len(parts) != 3 or parts[1] not in _PLY_FORMATS:
                raise MeshError(f"{path}:{ln}: unknown PLY format {' '.join(parts[1:])!r}")
            if parts[2] != "1.0":
                raise MeshError(f"{path}:{ln}: unsupported PLY version {parts[2]!r}")
            fmt = parts[1]
        elif key == "element":
            if len(parts) != 3:
                raise MeshError(f"{path}:{ln}: expected 'element <name> <count>'")
            try:
                count = int(parts[2])
            except ValueError:
                count = -1
            if count < 0:
                raise MeshError(f"{path}:{ln}: bad element count {parts[2]!r}")
            elems.append(_Elem(parts[1], count, ln))
        elif key == "property":
            if not elems:
                raise MeshError(f"{path}:{ln}: property before any element")
            if len(parts) >= 2 and parts[1] == "list":
                if len(parts) != 5:
                    raise MeshError(f"{path}:{ln}: expected 'property list <count type> <type> <name>'")
                ct, it = _PLY_TYPES.get(parts[2]), _PLY_TYPES.get(parts[3])
                if ct is None or it is None:
                    bad = parts[2] if ct is None else parts[3]
                    raise MeshError(f"{path}:{ln}: unknown property type {bad!r}")
                if ct[0] == "f":
                    raise MeshError(f"{path}:{ln}: list count type must be an integer type")
                elems[-1].props.append(_Prop(parts[4], it, ct))
            else:
                if len(parts) != 3:
                    raise MeshError(f"{path}:{ln}: expected 'property <type> <name>'")
                t = _PLY_TYPES.get(parts[1])
                if t is None:
                    raise MeshError(f"{path}:{ln}: unknown property type {parts[1]!r}")
                elems[-1].props.append(_Prop(parts[2], t))
        else:
            raise MeshError(f"{path}:{ln}: unknown PLY header line {key!r}")
    if fmt is None:
        raise MeshError(f"{path}: PLY header has no 'format' line")
    return fmt, elems, m.end(), nlines


class _Where:
    """Formats an error location for an element item (line or item number)."""

    def __init__(self, path, elem, item_lines=None):
        self.path, self.elem, self.item_lines = path, elem, item_lines

    def __call__(self, item, msg):
        if self.item_lines is not None:
            if item >= len(self.item_lines):
                return MeshError(f"{self.path}:{self.item_lines[-1] if len(self.item_lines) else 0}: {msg}")
            return MeshError(f"{self.path}:{self.item_lines[item]}: {msg}")
        return MeshError(f"{self.path}: {msg} (element {self.elem.name}, item {item})")


def _list_result(elem, cols, counts, flat):
    for p, c, f in zip([p for p in elem.props if p.is_list], counts, flat):
        cols[p.name] = (c, f)
    return cols


def _read_binary(path, data, pos, elem, end):
    """Read one binary element; returns ({name: array | (counts, flat)}, new pos)."""
    where = _Where(path, elem)
    n = elem.count
    avail = len(data) - pos
    if not elem.props:
        return {}, pos
    ms = elem.min_size()
    if ms and n * ms > avail:  # fail before allocating anything
        raise where(avail // ms, "truncated binary data")
    if not any(p.is_list for p in elem.props):
        dt = np.dtype([(f"p{j}", end + p.type) for j, p in enumerate(elem.props)])
        a = np.frombuffer(data, dt, n, pos) if n and dt.itemsize else np.zeros(n, dt)
        cols = {p.name: a[f"p{j}"] for j, p in enumerate(elem.props)}
        return cols, pos + n * dt.itemsize
    if n == 0:
        cols = {p.name: np.zeros(0, p.type) for p in elem.props if not p.is_list}
        z = [np.zeros(0, np.int64) for p in elem.props if p.is_list]
        return _list_result(elem, cols, z, [np.zeros(0, p.type) for p in elem.props if p.is_list]), pos

    # fast path: guess every item's lists are as long as the first item's
    fields, ks, q = [], [], pos
    try:
        for j, p in enumerate(elem.props):
            if p.is_list:
                (k,) = struct.unpack_from(end + _STRUCT[p.count_type], data, q)
                k = max(int(k), 0)
                ks.append(k)
                fields += [(f"n{j}", end + p.count_type), (f"p{j}", end + p.type, (k,))]
                q += np.dtype(p.count_type).itemsize + k * np.dtype(p.type).itemsize
            else:
                fields.append((f"p{j}", end + p.type))
                q += np.dtype(p.type).itemsize
    except struct.error:
        raise where(0, "truncated binary data") from None
    dt = np.dtype(fields)
    if n * dt.itemsize <= avail:
        a = np.frombuffer(data, dt, n, pos)
        lj = [j for j, p in enumerate(elem.props) if p.is_list]
        if all(np.all(a[f"n{j}"] == k) for j, k in zip(lj, ks)):
            cols = {p.name: a[f"p{j}"] for j, p in enumerate(elem.props) if not p.is_list}
            counts = [np.full(n, k, np.int64) for k in ks]
            flat = [a[f"p{j}"].reshape(-1) for j in lj]
            return _list_result(elem, cols, counts, flat), pos + n * dt.itemsize

    # slow path: item by item
    codes = [(p.is_list, struct.Struct(end + _STRUCT[p.count_type if p.is_list else p.type]),
              np.dtype(p.type)) for p in elem.props]
    scal = [[] for _ in elem.props]
    lcounts = [[] for _ in elem.props]
    lflat = [[] for _ in elem.props]
    size = len(data)
    for i in range(n):
        for j, (is_list, s, t) in enumerate(codes):
            if pos + s.size > size:
                raise where(i, "truncated binary data")
            (v,) = s.unpack_from(data, pos)
            pos += s.size
            if not is_list:
                scal[j].append(v)
                continue
            if v < 0:
                raise where(i, f"negative list length {v}")
            nb = v * t.itemsize
            if pos + nb > size:
                raise where(i, "truncated binary data")
            lcounts[j].append(v)
            lflat[j].append(np.frombuffer(data, t.newbyteorder(end), v, pos))
            pos += nb
    cols = {}
    for j, p in enumerate(elem.props):
        if p.is_list:
            c = np.array(lcounts[j], dtype=np.int64)
            f = np.concatenate(lflat[j]) if lflat[j] else np.zeros(0, p.type)
            cols[p.name] = (c, f)
        else:
            cols[p.name] = np.array(scal[j], dtype=p.type)
    return cols, pos


def _read_ascii(path, rows, line_nums, r, elem):
    """Read one ASCII element from token rows starting at row r.

    Returns (cols, new r, line numbers of the items).
    """
    n = elem.count
    if not elem.props or n == 0:
        cols = {p.name: (np.zeros(0, np.int64), np.zeros(0)) if p.is_list else np.zeros(0)
                for p in elem.props}
        return cols, r, np.zeros(0, np.int64)
    if r + n > len(rows):
        last = line_nums[-1] + 1 if line_nums else 1
        raise MeshError(f"{path}:{last}: file ends inside element {elem.name} "
                        f"({len(rows) - r} of {n} items present)")
    mine, lines = rows[r:r + n], line_nums[r:r + n]
    where = _Where(path, elem, lines)

    def floats(row_tokens, i):
        try:
            return np.array(row_tokens, dtype=np.float64)
        except (ValueError, OverflowError):
            for t in row_tokens:
                try:
                    float(t)
                except (ValueError, OverflowError):
                    raise where(i, f"bad number {t!r} in element {elem.name}") from None
            raise where(i, "bad number")  # unreachable

    def layout(row, i):  # expected token count and list lengths of one row
        q, ks = 0, []
        for p in elem.props:
            if p.is_list:
                if q >= len(row):
                    raise where(i, f"element {elem.name} item has {len(row)} values, expected more")
                try:
                    k = int(row[q])
                except ValueError:
                    raise where(i, f"bad list length {row[q]!r} in element {elem.name}") from None
                if k < 0:
                    raise where(i, f"negative list length {k}")
                ks.append(k)
                q += 1 + k
            else:
                q += 1
        if q != len(row):
            raise where(i, f"element {elem.name} item has {len(row)} values, expected {q}")
        return ks

    ks = layout(mine[0], 0)
    width = len(mine[0])
    lens = np.fromiter((len(x) for x in mine), dtype=np.int64, count=n)
    a = None
    if np.all(lens == width):
        try:
            a = np.array(mine, dtype=np.float64)
        except (ValueError, OverflowError):
            a = None
    cols = {}
    if a is not None:
        q, ok = 0, True
        spans = []
        for p in elem.props:
            if p.is_list:
                k = ks[len([s for s in spans if s[0] == "list"])]
                if not np.all(a[:, q] == k):
                    ok = False
                    break
                spans.append(("list", p, q, k))
                q += 1 + k
            else:
                spans.append(("scalar", p, q, 1))
                q += 1
        if ok:
            for kind, p, q, k in spans:
                if kind == "list":
                    cols[p.name] = (np.full(n, k, np.int64), a[:, q + 1:q + 1 + k].reshape(-1))
                else:
                    cols[p.name] = a[:, q]
            return cols, r + n, lines
    # slow path: row by row (rows differ in length or have a bad number)
    scal = {p.name: [] for p in elem.props if not p.is_list}
    lc = {p.name: [] for p in elem.props if p.is_list}
    lf = {p.name: [] for p in elem.props if p.is_list}
    for i, row in enumerate(mine):
        layout(row, i)
        v = floats(row, i)
        q = 0
        for p in elem.props:
            if p.is_list:
                k = int(v[q])
                lc[p.name].append(k)
                lf[p.name].append(v[q + 1:q + 1 + k])
                q += 1 + k
            else:
                scal[p.name].append(v[q])
                q += 1
    for p in elem.props:
        if p.is_list:
            f = np.concatenate(lf[p.name]) if lf[p.name] else np.zeros(0)
            cols[p.name] = (np.array(lc[p.name], np.int64), f)
        else:
            cols[p.name] = np.array(scal[p.name])
    return cols, r + n, lines


def load_ply(path) -> Mesh:
    """Stanford PLY (ascii, binary little/big endian); polygons are fanned."""
    # NaN payloads in float32 columns warn when widened; they are reported
    # as errors below, so the warning would only be noise on stderr
    with np.errstate(invalid="ignore", over="ignore"):
        try:
            return _load_ply(path)
        except (ValueError, OverflowError, MemoryError) as e:
            if isinstance(e, MeshError):
                raise
            raise MeshError(f"{path}: malformed PLY data ({e})") from None


def _load_ply(path) -> Mesh:
    path = Path(path)
    data = read_mesh_bytes(path)
    fmt, elems, body, nheader = _ply_header(path, data)
    name = path.stem

    vert = next((e for e in elems if e.name == "vertex"), None)
    face = next((e for e in elems if e.name == "face"), None)
    if vert is not None:
        for c in "xyz":
            p = vert.prop(c)
            if p is None:
                raise MeshError(f"{path}:{vert.line}: element vertex has no property {c!r}")
            if p.is_list:
                raise MeshError(f"{path}:{vert.line}: vertex property {c!r} is a list")
    flist = None
    if face is not None:
        flist = face.prop("vertex_indices") or face.prop("vertex_index")
        if flist is None or not flist.is_list:
            raise MeshError(f"{path}:{face.line}: element face has no list property vertex_indices")
        if flist.type[0] == "f":
            raise MeshError(f"{path}:{face.line}: vertex_indices must have an integer type")
    if vert is not None and vert.count > MAX_VERTICES:
        raise MeshError(f"{path}:{vert.line}: too many vertices ({vert.count})")

    got: dict[str, tuple] = {}
    if fmt == "ascii":
        text = data[body:].decode("latin-1").split("\n")
        rows, nums = [], []
        for ln, line in enumerate(text, nheader + 1):
            parts = line.split()
            if parts:
                rows.append(parts)
                nums.append(ln)
        # each item of an element with properties takes one line at least
        need = sum(e.count for e in elems if e.props)
        if need > len(rows):
            r = 0
            for e in elems:
                if e.props and r + e.count > len(rows):
                    raise MeshError(f"{path}:{(nums[-1] + 1) if nums else nheader + 1}: file ends "
                                    f"inside element {e.name} ({len(rows) - r} of {e.count} items present)")
                r += e.count if e.props else 0
        r = 0
        for e in elems:
            cols, r, lines = _read_ascii(path, rows, nums, r, e)
            if e is vert or e is face:
                got[e.name] = (cols, _Where(path, e, lines))
    else:
        end = _PLY_FORMATS[fmt]
        pos = body
        for e in elems:
            cols, pos = _read_binary(path, data, pos, e, end)
            if e is vert or e is face:
                got[e.name] = (cols, _Where(path, e))

    if face is None or face.count == 0:
        return Mesh.empty(name)
    if vert is None:
        raise MeshError(f"{path}: PLY has faces but no element vertex")

    vcols, vwhere = got["vertex"]
    positions = np.stack([np.asarray(vcols[c], dtype=np.float64) for c in "xyz"], axis=1)
    fin = np.isfinite(positions).all(axis=1)
    if not fin.all():
        raise vwhere(int(np.argmin(fin)), "non-finite vertex coordinate")
    normals = None
    if all(vert.prop(c) is not None and not vert.prop(c).is_list for c in ("nx", "ny", "nz")):
        normals = np.stack([np.asarray(vcols[c], dtype=np.float64) for c in ("nx", "ny", "nz")], axis=1)
        fin = np.isfinite(normals).all(axis=1)
        if not fin.all():
            raise vwhere(int(np.argmin(fin)), "non-finite vertex normal")

    fcols, fwhere = got["face"]
    counts, flat = fcols[flist.name]
    counts = np.asarray(counts, dtype=np.int64)
    small = counts < 3
    if small.any():
        i = int(np.argmax(small))
        raise fwhere(i, f"face with {counts[i]} vertices (need at least 3)")
    if flat.dtype.kind == "f":  # ASCII tokens are parsed as float
        nonint = flat != np.floor(flat)
        if nonint.any():
            k = int(np.argmax(nonint))
            i = int(np.searchsorted(np.cumsum(counts), k, side="right"))
            raise fwhere(i, f"vertex index {flat[k]!r} is not an integer")
    bad = (flat < 0) | (flat >= len(positions))  # before any cast can overflow
    if bad.any():
        k = int(np.argmax(bad))
        i = int(np.searchsorted(np.cumsum(counts), k, side="right"))
        shown = int(flat[k]) if flat.dtype.kind != "f" else f"{flat[k]:g}"
        raise fwhere(i, f"vertex index {shown} out of range ({len(positions)} vertices)")
    tri, _ = fan_triangles(counts)
    faces = flat.astype(np.int32)[tri]
    uv = None       # texture coordinates: vertex properties u v (or s t)
    for a, b in (("u", "v"), ("s", "t"), ("texture_u", "texture_v")):
        if all(vert.prop(c) is not None and not vert.prop(c).is_list for c in (a, b)):
            tc = np.stack([np.asarray(vcols[c], dtype=np.float64) for c in (a, b)], axis=1)
            fin = np.isfinite(tc).all(axis=1)
            if not fin.all():
                raise vwhere(int(np.argmin(fin)), "non-finite texture coordinate")
            uv = tc[faces]
            break
    return finish_mesh(name, positions, faces, normals, uv)
