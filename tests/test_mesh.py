"""Mesh loading (OBJ, PLY: manna.mesh) and procedural built-in scenes."""
from __future__ import annotations

import hashlib
import struct
import time
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from manna.camera import look_at, perspective
from manna.errors import MannaError, MeshError
from manna.mesh import shapes
from manna.mesh.load import load_mesh
from manna.mesh.obj import load_obj
from manna.mesh.ply import load_ply
from manna.mesh.mesh import Mesh, vertex_normals
from manna.mesh.shapes import (BUILTIN_SCENES, make_builtin, make_builtin_fixed,
                               mean_visible_area)
from meshdata import DATA, MESHES, mesh_file
from mannavisa.errors import INPUT_ERRORS, UserError, user_message



def write(tmp_path, name, text):
    p = tmp_path / name
    p.write_text(text)
    return p


def face_normals(m: Mesh) -> np.ndarray:
    p = m.positions[m.faces]
    return np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0])


def as_triangle_set(m: Mesh):
    """Triangles as position triples, rotation-invariant, for comparisons."""
    out = set()
    for f in m.faces:
        t = [tuple(np.round(m.positions[i], 9)) for i in f]
        k = min(range(3), key=lambda i: t[i])
        out.add(tuple(t[k:] + t[:k]))
    return out


SQUARE_V = "v 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\n"


# --- OBJ ------------------------------------------------------------------

@pytest.mark.parametrize("face", [
    "f 1 2 3",
    "f 1/1 2/2 3/3",
    "f 1//1 2//1 3//1",
    "f 1/1/1 2/2/1 3/3/1",
    "f -4 -3 -2",
    "f -4/-3 -3/-2 -2/-1",
    "f -4//-1 -3//-1 -2//-1",
    "f -4/-3/-1 -3/-2/-1 -2/-1/-1",
])
def test_obj_index_forms(tmp_path, face):
    text = SQUARE_V + "vt 0 0\nvt 1 0\nvt 1 1\nvn 0 0 1\n" + face + "\n"
    m = load_mesh(write(tmp_path, "t.obj", text))
    assert m.n_faces == 1
    assert m.faces.dtype == np.int32 and m.positions.dtype == np.float64
    np.testing.assert_allclose(m.positions[m.faces[0]], [[0, 0, 0], [1, 0, 0], [1, 1, 0]])
    np.testing.assert_allclose(m.normals[m.faces[0]], [[0, 0, 1]] * 3)


def test_obj_negative_indices_are_relative_to_the_line(tmp_path):
    # -1 means "the last vertex so far", not the last in the file
    text = "v 0 0 0\nv 1 0 0\nv 0 1 0\nf -3 -2 -1\nv 5 5 5\nv 6 5 5\nv 5 6 5\nf -3 -2 -1\n"
    m = load_mesh(write(tmp_path, "neg.obj", text))
    np.testing.assert_allclose(m.positions[m.faces[0]], [[0, 0, 0], [1, 0, 0], [0, 1, 0]])
    np.testing.assert_allclose(m.positions[m.faces[1]], [[5, 5, 5], [6, 5, 5], [5, 6, 5]])


def test_obj_w_and_ignored_statements(tmp_path):
    text = ("# comment\nmtllib x.mtl\no thing\ng grp\ns 1\nusemtl red\n\n"
            "v 0 0 0 1.0\nv 1 0 0 1.0\nv 0 1 0 1.0  # inline comment\n"
            "vp 0.5\nl 1 2\np 1\nf 1 2 3 # tail\n")
    m = load_mesh(write(tmp_path, "ign.obj", text))
    assert m.n_faces == 1 and m.n_vertices == 3
    assert m.name == "ign"


def test_obj_line_continuation(tmp_path):
    m = load_mesh(write(tmp_path, "c.obj", "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 \\\n2 3\n"))
    np.testing.assert_array_equal(m.faces, [[0, 1, 2]])


def test_obj_crlf(tmp_path):
    p = tmp_path / "crlf.obj"
    p.write_bytes(b"v 0 0 0\r\nv 1 0 0\r\nv 0 1 0\r\nf 1 2 3\r\n")
    assert load_mesh(p).n_faces == 1


def test_fan_quad_and_pentagon(tmp_path):
    text = SQUARE_V + "v 0.5 1.5 0\nf 1 2 3 4\nf 1 2 3 5 4\n"
    m = load_mesh(write(tmp_path, "fan.obj", text))
    np.testing.assert_array_equal(m.faces, [[0, 1, 2], [0, 2, 3],
                                            [0, 1, 2], [0, 2, 4], [0, 4, 3]])


CUBE = """\
v -1 -1 -1
v  1 -1 -1
v  1  1 -1
v -1  1 -1
v -1 -1  1
v  1 -1  1
v  1  1  1
v -1  1  1
vn 0 0 -1
vn 0 0 1
vn 0 -1 0
vn 0 1 0
vn -1 0 0
vn 1 0 0
f 1//1 4//1 3//1 2//1
f 5//2 6//2 7//2 8//2
f 1//3 2//3 6//3 5//3
f 4//4 8//4 7//4 3//4
f 1//5 5//5 8//5 4//5
f 2//6 3//6 7//6 6//6
"""


def test_deindex_cube(tmp_path):
    m = load_mesh(write(tmp_path, "cube.obj", CUBE))
    assert m.n_vertices == 24 and m.n_faces == 12
    # each output vertex is one (position, normal) pair, all distinct
    pairs = {tuple(np.r_[p, n]) for p, n in zip(m.positions, m.normals)}
    assert len(pairs) == 24
    # faces are counter-clockwise seen from outside: the face normal agrees
    fn = face_normals(m)
    for k in range(3):
        np.testing.assert_allclose(np.sign(fn), np.sign(m.normals[m.faces[:, k]]))


def test_partial_normals_fall_back_to_computed(tmp_path):
    text = SQUARE_V + "vn 1 0 0\nf 1//1 2//1 3//1\nf 1 3 4\n"
    m = load_mesh(write(tmp_path, "part.obj", text))
    assert m.n_vertices == 4  # not de-indexed: positions as in the file
    np.testing.assert_allclose(m.normals, [[0, 0, 1]] * 4)


def test_area_weighted_normals(tmp_path):
    # vertex 1 is shared by a big triangle (normal +z, area 2) and a small one
    # (normal +y, area 1/2): weighting by area gives (0, 1, 4)/|..|; an
    # unweighted mean would give (0, 1, 1)/sqrt(2).
    text = "v 0 0 0\nv 2 0 0\nv 0 2 0\nv 0 0 1\nv 1 0 0\nf 1 2 3\nf 1 4 5\n"
    m = load_mesh(write(tmp_path, "aw.obj", text))
    np.testing.assert_allclose(m.normals[0], np.array([0, 1, 4]) / np.sqrt(17))
    np.testing.assert_allclose(m.normals[1], [0, 0, 1])
    np.testing.assert_allclose(m.normals[3], [0, 1, 0])


def test_zero_length_normals_become_z(tmp_path):
    # vertex 4 is isolated, 5..7 only touch a degenerate face
    text = ("v 0 0 0\nv 1 0 0\nv 0 0 1\nv 9 9 9\nv 2 2 2\nv 3 3 3\nv 4 4 4\n"
            "f 1 2 3\nf 5 6 7\n")
    m = load_mesh(write(tmp_path, "z.obj", text))
    assert m.n_faces == 2  # the degenerate face is kept
    np.testing.assert_allclose(m.normals[0], [0, -1, 0])
    np.testing.assert_allclose(m.normals[3:], [[0, 0, 1]] * 4)


def test_file_normals_normalised_and_zero_replaced(tmp_path):
    text = ("v 0 0 0\nv 1 0 0\nv 0 1 0\nvn 0 0 5\nvn 0 0 0\n"
            "f 1//1 2//1 3//2\n")
    m = load_mesh(write(tmp_path, "n.obj", text))
    np.testing.assert_allclose(np.linalg.norm(m.normals, axis=1), 1.0)
    np.testing.assert_allclose(m.normals, [[0, 0, 1]] * 3)


def test_vertices_without_faces_give_empty_mesh(tmp_path):
    """The OBJ reader makes an empty mesh of a file without faces; loading
    it as a scene's mesh is an input error naming the file."""
    m = load_obj(write(tmp_path, "nf.obj", SQUARE_V))
    assert m.n_faces == 0 and m.n_vertices == 0 and m.faces.shape == (0, 3)
    assert load_obj(write(tmp_path, "blank.obj", "")).n_faces == 0
    for name in ("nf.obj", "blank.obj"):
        with pytest.raises(MeshError, match=f"{name}: no triangles"):
            load_mesh(tmp_path / name)


# --- PLY ------------------------------------------------------------------

PLY_V = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0], [0.5, 0.5, 1]], float)
PLY_N = np.array([[0, 0, 2], [0, 0, 1], [0, 0, 1], [0, 0, 1], [0, 1, 1]], float)
PLY_F = [[0, 1, 2], [0, 2, 3], [1, 2, 4, 3]]  # two triangles and a quad
_FMT = {"char": "b", "uchar": "B", "short": "h", "ushort": "H", "int": "i",
        "uint": "I", "float": "f", "double": "d", "int8": "b", "uint8": "B",
        "int16": "h", "uint16": "H", "int32": "i", "uint32": "I",
        "float32": "f", "float64": "d"}


def ply_bytes(fmt, verts, faces, *, normals=None, vtype="float", ctype="uchar",
              itype="int", list_name="vertex_indices", extras=True):
    """A PLY file with extra properties and an extra element to skip."""
    h = ["ply", f"format {fmt} 1.0", "comment made by the test"]
    h += [f"element vertex {len(verts)}", f"property {vtype} x", "property uchar red",
          f"property {vtype} y", f"property {vtype} z"]
    if normals is not None:
        h += ["property double nx", "property double ny", "property double nz"]
    if extras:
        h += ["element material 2", "property list uchar short ids", "property float shine"]
    h += [f"element face {len(faces)}", f"property list {ctype} {itype} {list_name}",
          "property uchar flags", "end_header"]
    head = ("\n".join(h) + "\n").encode()
    cast = int if _FMT[vtype] not in "fd" else float
    vrows, mrows, frows = [], [], []
    for i, v in enumerate(verts):
        row = [("v", cast(v[0])), ("B", 7), ("v", cast(v[1])), ("v", cast(v[2]))]
        if normals is not None:
            row += [("d", float(c)) for c in normals[i]]
        vrows.append(row)
    if extras:
        mrows = [[("B", 3), ("h", 1), ("h", 2), ("h", 3), ("f", 0.5)],
                 [("B", 0), ("f", 1.5)]]
    for f in faces:
        frows.append([("c", len(f))] + [("i", int(k)) for k in f] + [("B", 1)])
    codes = {"v": _FMT[vtype], "c": _FMT[ctype], "i": _FMT[itype]}
    rows = vrows + mrows + frows
    if fmt == "ascii":
        return head + "".join(" ".join(str(x) for _, x in r) + "\n" for r in rows).encode()
    end = "<" if fmt == "binary_little_endian" else ">"
    body = b"".join(struct.pack(end + "".join(codes.get(c, c) for c, _ in r),
                                *[x for _, x in r]) for r in rows)
    return head + body


FORMATS = ["ascii", "binary_little_endian", "binary_big_endian"]


@pytest.mark.parametrize("fmt", FORMATS)
def test_ply_round_trip(tmp_path, fmt):
    obj = "".join(f"v {x} {y} {z}\n" for x, y, z in PLY_V)
    obj += "".join("f " + " ".join(str(k + 1) for k in f) + "\n" for f in PLY_F)
    ref = load_mesh(write(tmp_path, "ref.obj", obj))
    p = tmp_path / "m.ply"
    p.write_bytes(ply_bytes(fmt, PLY_V, PLY_F))
    m = load_mesh(p)
    assert m.name == "m"
    np.testing.assert_array_equal(m.positions, PLY_V)
    np.testing.assert_array_equal(m.faces, [[0, 1, 2], [0, 2, 3], [1, 2, 4], [1, 4, 3]])
    np.testing.assert_allclose(m.normals, ref.normals)


@pytest.mark.parametrize("fmt", FORMATS)
def test_ply_file_normals(tmp_path, fmt):
    p = tmp_path / "n.ply"
    p.write_bytes(ply_bytes(fmt, PLY_V, PLY_F, normals=PLY_N))
    m = load_mesh(p)
    ref = PLY_N / np.linalg.norm(PLY_N, axis=1)[:, None]
    np.testing.assert_allclose(m.normals, ref)


@pytest.mark.parametrize("fmt", FORMATS)
@pytest.mark.parametrize("vtype,ctype,itype", [
    ("double", "uint8", "uint32"), ("short", "int", "int"), ("int8", "ushort", "int16"),
    ("float64", "char", "ushort"), ("uchar", "uint", "uchar"),
])
def test_ply_types(tmp_path, fmt, vtype, ctype, itype):
    p = tmp_path / "types.ply"
    # triangles only: the binary fast path (one structured dtype) applies
    p.write_bytes(ply_bytes(fmt, PLY_V, PLY_F[:2], vtype=vtype, ctype=ctype, itype=itype,
                            list_name="vertex_index"))
    m = load_mesh(p)
    exp = PLY_V.astype(int) if vtype in ("short", "int8", "uchar") else PLY_V
    np.testing.assert_array_equal(m.positions, exp)
    np.testing.assert_array_equal(m.faces, [[0, 1, 2], [0, 2, 3]])


@settings(max_examples=30, derandomize=True, deadline=None)
@given(st.lists(st.lists(st.integers(0, 4), min_size=3, max_size=6), min_size=1, max_size=12))
def test_ply_formats_agree(tmp_path_factory, faces):
    d = tmp_path_factory.mktemp("agree")
    meshes = []
    for fmt in FORMATS:
        p = d / f"{fmt}.ply"
        p.write_bytes(ply_bytes(fmt, PLY_V, faces, extras=False))
        meshes.append(load_mesh(p))
    assert meshes[0].n_faces == sum(len(f) - 2 for f in faces)
    for m in meshes[1:]:
        np.testing.assert_array_equal(m.faces, meshes[0].faces)
        np.testing.assert_array_equal(m.normals, meshes[0].normals)


@pytest.mark.parametrize("fmt", ["ascii", "binary_little_endian"])
def test_ply_crlf_header(tmp_path, fmt):
    raw = ply_bytes(fmt, PLY_V, PLY_F)
    head, body = raw.split(b"end_header\n", 1)
    if fmt == "ascii":
        body = body.replace(b"\n", b"\r\n")
    p = tmp_path / "crlf.ply"
    p.write_bytes(head.replace(b"\n", b"\r\n") + b"end_header\r\n" + body)
    np.testing.assert_array_equal(load_mesh(p).positions, PLY_V)


def test_quick_empty_check_agrees_with_the_loader(tmp_path):
    """check_not_empty (the launcher's scan) refuses what load_mesh finds
    empty, with the same line, and passes the test meshes."""
    from manna.mesh.load import check_not_empty
    for name in MESHES:
        check_not_empty(mesh_file(name))
    cases = {"nf.obj": SQUARE_V, "blank.obj": "", "pts.ply": ply_bytes("ascii", PLY_V, [], extras=False),
             "pts2.ply": ply_bytes("binary_little_endian", PLY_V, [], extras=False)}
    for name, data in cases.items():
        p = tmp_path / name
        p.write_bytes(data if isinstance(data, bytes) else data.encode())
        with pytest.raises(MeshError) as a:
            load_mesh(p)
        with pytest.raises(MeshError) as b:
            check_not_empty(p)
        assert str(a.value) == str(b.value)


def test_ply_no_faces_is_empty(tmp_path):
    p = tmp_path / "pts.ply"
    p.write_bytes(ply_bytes("ascii", PLY_V, [], extras=False))
    assert load_ply(p).n_faces == 0
    q = tmp_path / "novert.ply"
    q.write_bytes(b"ply\nformat binary_little_endian 1.0\nelement vertex 0\n"
                  b"property float x\nproperty float y\nproperty float z\nend_header\n")
    assert load_ply(q).n_faces == 0
    for f in (p, q):
        with pytest.raises(MeshError, match=f"{f.name}: no triangles"):
            load_mesh(f)


# --- errors ---------------------------------------------------------------

def check_error(path, *fragments, line=None):
    with pytest.raises(MeshError) as e:
        load_mesh(path)
    # manna's own error, no application class; the application takes it
    # as bad input and prints this one line
    assert isinstance(e.value, MannaError) and not isinstance(e.value, UserError)
    assert isinstance(e.value, INPUT_ERRORS)
    msg = user_message(e.value)
    assert "\n" not in msg and msg.isprintable()
    assert path.name in msg
    if line is not None:
        assert f"{path.name}:{line}:" in msg, msg
    for f in fragments:
        assert f in msg, msg
    return msg


@pytest.mark.parametrize("text,line,frag", [
    ("v 0 0 0\nv 1 x 0\n", 2, "bad number"),
    ("v 0 0 0\nv 1 0\n", 2, "3 coordinates"),
    ("vn 0 0\n", 1, "3 coordinates"),
    ("v 0 0 0\nv nan 0 0\nv 0 1 0\nf 1 2 3\n", 2, "non-finite"),
    ("v 0 0 0\nv 1 0 0\nv 0 inf 0\nf 1 2 3\n", 3, "non-finite"),
    (SQUARE_V + "f 1 2 0\n", 5, "index 0"),
    (SQUARE_V + "f 1 2 9\n", 5, "out of range"),
    (SQUARE_V + "f 1 2 -5\n", 5, "out of range"),
    (SQUARE_V + "f 1 -2 x\n", 5, "bad vertex index"),
    (SQUARE_V + "\n\nf 1 2\n", 7, "face with 2 vertices"),
    (SQUARE_V + "f 1//1 2//1 3//1\n", 5, "normal index 1 out of range"),
    (SQUARE_V + "vt 0 0\nf 1/2 2/1 3/1\n", 6, "texture index 2"),
    (SQUARE_V + "f 1/1/1/1 2 3\n", 5, "bad face vertex"),
    (SQUARE_V + "f /1 2 3\n", 5, "bad face vertex"),
    (SQUARE_V + "f 1 2 3\nbogus 1 2\n", 6, "unknown OBJ statement"),
    ("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 99999999999999999999999\n", 4, ""),
])
def test_obj_errors(tmp_path, text, line, frag):
    check_error(write(tmp_path, "bad.obj", text), frag, line=line)


@pytest.mark.parametrize("text,frag", [
    ("v 0 0 0\nv 1 0 0\nf 1 2 5\n", "vertex index 5 out of range (2 vertices in the file)"),
    ("v 0 0 0\nf 1 -2 1\nv 1 0 0\nv 0 1 0\n", "vertex index -2 out of range (1 vertex defined before it)"),
    ("v 0 0 0\nv 1 0 0\nv 0 1 0\nvn 0 0 1\nf 1//1 2//1 3//2\n", "normal index 2 out of range (1 normal in the file)"),
    ("v 0 0 0\nv 1 0 0\nv 0 1 0\nvt 0 0\nvt 1 0\nf 1/3 2/1 3/1\n",
     "texture index 3 out of range (2 texture coordinates in the file)"),
])
def test_obj_index_errors_count_in_words(tmp_path, text, frag):
    """'2 vertices', '1 vertex', never '2 vertexs'."""
    check_error(write(tmp_path, "bad.obj", text), frag)


def test_obj_binary_garbage(tmp_path):
    p = tmp_path / "garbage.obj"
    p.write_bytes(bytes(range(256)) * 4)
    check_error(p, line=1)


def test_unknown_extension_and_missing_file(tmp_path):
    check_error(write(tmp_path, "mesh.stl", "solid x\n"), "unsupported")
    check_error(tmp_path / "absent.obj", "cannot read")


HDR = "ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\n" \
      "property float z\nelement face 1\nproperty list uchar int vertex_indices\nend_header\n"


@pytest.mark.parametrize("text,line,frag", [
    ("plx\n", 1, "not a PLY"),
    ("ply\nformat ascii 1.0\nelement vertex 1\n", None, "end_header"),
    ("ply\nformat binary_middle_endian 1.0\nend_header\n", 2, "unknown PLY format"),
    ("ply\nformat ascii 2.0\nend_header\n", 2, "version"),
    ("ply\nelement vertex 0\nend_header\n", None, "format"),
    ("ply\nformat ascii 1.0\nproperty float x\nend_header\n", 3, "before any element"),
    ("ply\nformat ascii 1.0\nelement vertex 1\nproperty quad x\nend_header\n", 4, "type"),
    ("ply\nformat ascii 1.0\nelement vertex -1\nend_header\n", 3, "element count"),
    ("ply\nformat ascii 1.0\nelement vertex 1\nproperty list float int x\nend_header\n",
     4, "count type"),
    ("ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\nproperty float y\n"
     "end_header\n0 0\n", 3, "no property 'z'"),
    ("ply\nformat ascii 1.0\nwhatever\nend_header\n", 3, "unknown PLY header"),
    (HDR + "0 0 0\n1 q 0\n0 1 0\n3 0 1 2\n", 11, "bad number"),
    (HDR + "0 0 0\n1 0 0\n0 nan 0\n3 0 1 2\n", 12, "non-finite"),
    (HDR + "0 0 0\n1 0 0\n0 1\n3 0 1 2\n", 12, "values"),
    (HDR + "0 0 0\n1 0 0\n0 1 0\n3 0 1 3\n", 13, "out of range"),
    (HDR + "0 0 0\n1 0 0\n0 1 0\n3 0 1 -1\n", 13, "out of range"),
    (HDR + "0 0 0\n1 0 0\n0 1 0\n2 0 1\n", 13, "face with 2"),
    (HDR + "0 0 0\n1 0 0\n0 1 0\n3 0 1\n", 13, "values"),
    (HDR + "0 0 0\n1 0 0\n0 1 0\n3 0 1.5 2\n", 13, "not an integer"),
    (HDR + "0 0 0\n1 0 0\n", 12, "file ends"),
    (HDR.replace("vertex 3", "vertex 2000000000"), 10, "file ends"),
])
def test_ply_ascii_errors(tmp_path, text, line, frag):
    check_error(write(tmp_path, "bad.ply", text), frag, line=line)


def binary_ply(tmp_path, body, nverts=3, nfaces=2, ctype="uchar"):
    h = ("ply\nformat binary_little_endian 1.0\n"
         f"element vertex {nverts}\nproperty float x\nproperty float y\nproperty float z\n"
         f"element face {nfaces}\nproperty list {ctype} int vertex_indices\nend_header\n")
    p = tmp_path / "bin.ply"
    p.write_bytes(h.encode() + body)
    return p


VERTS3 = struct.pack("<9f", 0, 0, 0, 1, 0, 0, 0, 1, 0)


def test_ply_binary_errors(tmp_path):
    tri = struct.pack("<B3i", 3, 0, 1, 2)
    check_error(binary_ply(tmp_path, VERTS3 + tri + tri[:-2]), "truncated",
                "(element face, item 1)")
    check_error(binary_ply(tmp_path, VERTS3[:20]), "truncated", "element vertex, item 1")
    check_error(binary_ply(tmp_path, VERTS3 + tri + struct.pack("<B3i", 3, 0, 1, 3)),
                "out of range", "(element face, item 1)")
    check_error(binary_ply(tmp_path, VERTS3 + tri + struct.pack("<B2i", 2, 0, 1)),
                "face with 2", "(element face, item 1)")
    # mixed list lengths take the slow path; the truncation is still located
    quad = struct.pack("<B4i", 4, 0, 1, 2, 1)
    check_error(binary_ply(tmp_path, VERTS3 + tri + quad + quad[:5], nfaces=3),
                "truncated", "(element face, item 2)")
    check_error(binary_ply(tmp_path, VERTS3 + tri + struct.pack("<b3i", -3, 0, 1, 2),
                           ctype="char"), "negative list length", "item 1")
    check_error(binary_ply(tmp_path, VERTS3.replace(struct.pack("<f", 1), struct.pack("<f", np.inf), 1)
                           + tri + tri), "non-finite", "(element vertex, item 1)")
    # a huge list length must fail at once instead of allocating
    check_error(binary_ply(tmp_path, VERTS3 + tri + struct.pack("<I3i", 2**32 - 1, 0, 1, 2),
                           ctype="uint"), "truncated", "item 1")


def test_ply_huge_count_fails_fast(tmp_path):
    """A count the file cannot hold fails before anything of its size is
    allocated or looped over: CPU time (not wall: the machine may be
    loaded) and the peak of what Python and numpy allocate (numpy reports
    its buffers to tracemalloc; an array of 10**9 vertices is 12 GB)."""
    import tracemalloc
    for d in ("v9", "v15", "f12"):
        (tmp_path / d).mkdir()
    paths = [binary_ply(tmp_path / "v9", VERTS3, nverts=10**9),
             binary_ply(tmp_path / "v15", VERTS3, nverts=10**15),
             binary_ply(tmp_path / "f12", VERTS3 + struct.pack("<B3i", 3, 0, 1, 2), nfaces=10**12)]
    tracemalloc.start()
    try:
        t = time.process_time()
        check_error(paths[0], "truncated", "element vertex")
        check_error(paths[1], "too many vertices")
        check_error(paths[2], "truncated", "element face")
        cpu = time.process_time() - t
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert cpu < 1.0, f"{cpu:.2f} s of CPU"
    assert peak < 16 << 20, f"{peak / 2**20:.0f} MiB allocated at the peak"


def test_ply_binary_mixed_polygons_slow_path(tmp_path):
    tri = struct.pack("<B3i", 3, 0, 1, 2)
    quad = struct.pack("<B4i", 4, 0, 1, 2, 1)
    m = load_mesh(binary_ply(tmp_path, VERTS3 + tri + quad + tri, nfaces=3))
    np.testing.assert_array_equal(m.faces, [[0, 1, 2], [0, 1, 2], [0, 2, 1], [0, 1, 2]])


# --- transforms -----------------------------------------------------------

def test_transformed():
    m = make_builtin_fixed("sphere", 8)
    s = np.diag([2.0, 1.0, 1.0, 1.0])
    s[:3, 3] = [1, 2, 3]
    t = m.transformed(s)
    np.testing.assert_allclose(t.positions, m.positions * [2, 1, 1] + [1, 2, 3])
    # normal of an ellipsoid x^2/4 + y^2 + z^2 = 1 ~ (x/4, y, z) at (2x0, y0, z0)
    p = m.positions
    exp = np.c_[p[:, 0] / 2, p[:, 1], p[:, 2]]
    exp /= np.linalg.norm(exp, axis=1)[:, None]
    np.testing.assert_allclose(t.normals, exp, atol=1e-12)
    np.testing.assert_array_equal(t.faces, m.faces)
    mirror = m.transformed(np.diag([-1.0, 1, 1, 1]))
    assert np.all(np.einsum("ij,ij->i", face_normals(mirror),
                            mirror.normals[mirror.faces[:, 0]]) > 0)
    e = Mesh.empty("e").transformed(np.eye(4))
    assert e.n_faces == 0 and e.name == "e"


# --- the public test meshes (tests/data/) ------------------------------------

@pytest.mark.parametrize("name", sorted(MESHES))
def test_test_meshes(name):
    """Each test mesh is in the repository, as tests/data/README.md lists
    it (SHA-256 of the OBJ text), and loads to its counts."""
    path = mesh_file(name)
    readme = (DATA / "README.md").read_text()
    assert f"{hashlib.sha256(path.read_bytes()).hexdigest()}  {name}" in readme
    for f in DATA.iterdir():
        assert f.stat().st_size < 1 << 20, f"{f.name}: a test file of 1 MB or more"
    faces, verts = MESHES[name]
    # (its load time is a benchmark's business: at a load of 11 on the two
    # cores a 1 s bound here failed the bunny at 1.16 s)
    m = load_mesh(path)
    assert m.n_faces == faces
    if verts is not None:
        assert m.n_vertices == verts
    assert m.faces.min() >= 0 and m.faces.max() < m.n_vertices
    assert np.isfinite(m.positions).all()
    np.testing.assert_allclose(np.linalg.norm(m.normals, axis=1), 1.0)
    if name == "stanford-bunny.obj":
        assert 0.15 < np.ptp(m.positions[:, 1]) < 0.16


# --- built-in scenes ------------------------------------------------------

@pytest.mark.parametrize("name", BUILTIN_SCENES)
def test_builtin_geometry(name):
    m = make_builtin_fixed(name, 12)
    assert m.n_faces > 0 and m.faces.max() < m.n_vertices
    np.testing.assert_allclose(np.linalg.norm(m.normals, axis=1), 1.0)
    # counter-clockwise from outside: face cross products point along normals
    fn = face_normals(m)
    assert np.all(np.einsum("ij,ij->i", fn, m.normals[m.faces].sum(axis=1)) > 0)
    # closed surfaces: every edge used once in each direction
    e = np.concatenate([m.faces[:, [0, 1]], m.faces[:, [1, 2]], m.faces[:, [2, 0]]])
    fwd = {tuple(x) for x in e}
    assert len(fwd) == len(e) and fwd == {(b, a) for a, b in fwd}


def test_builtin_shapes_analytic():
    s = make_builtin_fixed("sphere", 10)
    np.testing.assert_allclose(np.linalg.norm(s.positions, axis=1), 1.0)
    np.testing.assert_allclose(s.normals, s.positions, atol=1e-12)
    t = make_builtin_fixed("torus", 10)
    ring = np.c_[t.positions[:, 0], np.zeros(len(t.positions)), t.positions[:, 2]]
    ring /= np.linalg.norm(ring, axis=1)[:, None]
    tube = t.positions - ring
    np.testing.assert_allclose(np.linalg.norm(tube, axis=1), 0.35)
    np.testing.assert_allclose(t.normals, tube / 0.35, atol=1e-12)
    g = make_builtin_fixed("spheres", 6)
    assert g.n_faces == 9 * make_builtin_fixed("sphere", 6).n_faces
    np.testing.assert_allclose(g.positions[:, 2].max(), 0.3)
    np.testing.assert_allclose(g.positions[:, 0].max(), 1.1)
    np.testing.assert_allclose(g.positions[:, 1].min(), -1.1)


@pytest.mark.parametrize("name", BUILTIN_SCENES)
def test_builtin_resolution_is_capped(name):
    assert make_builtin_fixed(name, 1).n_faces >= 8
    for n in (3, 7, 20):  # the count formula behind the cap is exact
        assert shapes._triangles_at(name, n) == make_builtin_fixed(name, n).n_faces
    top = shapes._max_resolution(name)
    assert shapes._triangles_at(name, top) <= 4_000_000 < shapes._triangles_at(name, top + 1)


def test_front_facing_sign():
    # a counter-clockwise triangle facing a camera on +z counts; reversed, not
    view, proj = look_at((0, 0, 3), (0, 0, 0), (0, 1, 0)), perspective(45, 1.25, 0.1, 10)
    p = np.array([[0, 0, 0], [0.1, 0, 0], [0, 0.1, 0]], float)
    ccw = Mesh(p, np.tile([0, 0, 1.0], (3, 1)), np.array([[0, 1, 2]]), "t")
    cw = Mesh(p, ccw.normals, np.array([[0, 2, 1]]), "t")
    area, n = mean_visible_area(ccw, proj @ view, 1280, 1024)
    assert n == 1 and area > 0
    assert mean_visible_area(cw, proj @ view, 1280, 1024) == (0.0, 0)


@pytest.mark.parametrize("target", [15, 100])
def test_polygon_size_calibration(target):
    w, h = 1280, 1024
    view = look_at((0, 0, 3), (0, 0, 0), (0, 1, 0))
    proj = perspective(45, w / h, 0.1, 100)
    m = make_builtin("sphere", polygon_pixels=target, view=view, proj=proj, width=w, height=h)
    area, n = mean_visible_area(m, proj @ view, w, h)
    assert n > 100
    assert abs(area - target) <= 0.1 * target, (area, target)


def test_calibration_uses_model_matrix():
    w, h = 640, 480
    view = look_at((0, 0, 3), (0, 0, 0), (0, 1, 0))
    proj = perspective(45, w / h, 0.1, 100)
    model = np.diag([0.5, 0.5, 0.5, 1.0])
    m = make_builtin("torus", polygon_pixels=20, view=view, proj=proj, width=w, height=h,
                     model=model)
    area, _ = mean_visible_area(m, proj @ view @ model, w, h)
    assert abs(area - 20) <= 2.0


def test_builtin_bad_name():
    with pytest.raises(MeshError, match="cube"):
        make_builtin_fixed("cube", 10)


def test_vertex_normals_empty():
    assert vertex_normals(np.zeros((0, 3)), np.zeros((0, 3), int)).shape == (0, 3)
