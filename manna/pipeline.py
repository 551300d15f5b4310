"""The MANNA geometry process of one node for one channel, stages chained:

    transform -> cull -> clip -> project (perspective divide, viewport)
    -> setup (parameter sets)

Geometry and setup run on the numba fast path (manna.fast) or, with FAST
False, on the numpy reference stages (manna.geometry, manna.setup); and
the merge of consecutive parts (objects) of a face list.  Used as is by
the single-process renderer and by every emulated MANNA node.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


from visa.shading import METHODS, ShadingMethod
from visa.state import copy_into
from visa.texture import NO_TEXTURE

from .extend import extend, polar_angles
from .fast.geometry import geometry_fast
from .fast.setup import fast_setup
from .geometry import geometry_reference
from .reflectance import Lighting
from .setup import phong_side_data, setup
from .subdivide import fold_to_parents, subdivide_for_view
from .texsetup import texture_records, vertex_uv
from .transform import Triangles

G_SCALE = 4095.0 / 4096.0   # Gouraud lightness so that 1.0 reads as RM_ONE
#: numba fast path for geometry and setup (manna.fast); False runs the
#: numpy stages it is held against (tests/test_fastpath.py)
FAST = True


@dataclass
class NodeOutput:
    packed: np.ndarray                      # (M, record) uint8
    side: np.ndarray | None                 # (M, 3, 9) float64, phong only
    stats: dict = field(default_factory=dict)
    normals: np.ndarray | None = None       # (M, 3, 3) eye normals of what was set up
    win: np.ndarray | None = None           # (M, 3, 3) window coordinates of what was set up


def geometry(mesh, model, view, proj, width, height, face_index=None, *, need_clip=True,
             need_eye=True):
    """transform, cull, clip, project; returns (Triangles, window coords, stats).
    need_clip / need_eye False: the fast path may leave the Triangles'
    clip / eye out (NaN, read-only stand-ins); the numpy stages fill them."""
    # huge coordinates may overflow to inf/nan: such triangles are counted
    # as non-finite or fail the facing test (NaN > 0 is false) and dropped
    with np.errstate(over="ignore", invalid="ignore"):
        if FAST and face_index is None:
            return geometry_fast(mesh, model, view, proj, width, height, need_clip=need_clip,
                                 need_eye=need_eye)
        return geometry_reference(mesh, model, view, proj, width, height, face_index)


def shade_values(method: ShadingMethod, tris: Triangles, lighting: Lighting, local_viewer: bool):
    """What the method's RGB pipeline interpolates (visa.shading
    `interpolates`): normals, Gouraud lightness or polar angles."""
    if method.interpolates == "polar-angles":
        return polar_angles(tris.normal)[0]
    if method.interpolates == "normal":
        return tris.normal
    if local_viewer:
        v = -tris.eye / np.linalg.norm(tris.eye, axis=-1, keepdims=True)
    else:
        v = np.broadcast_to(np.array([0.0, 0.0, 1.0]), tris.eye.shape)
    return lighting.lightness(tris.normal, v) * G_SCALE


def node_frame(mesh, cfg: dict, lighting: Lighting, model, view, proj, face_index=None,
               rm_index: int = 0, hue: float | None = None, saturation: float | None = None,
               transparency: float = 0.0, tex_id: int | None = None) -> NodeOutput:
    """Geometry and setup of (a part of) the mesh for one channel; hue,
    saturation: an object's own (default the [scene] ones); transparency
    0..1 goes into the parameter set's transparency byte; tex_id: in a
    textured scene the object's texture id (visa.texture.NO_TEXTURE:
    none), each parameter set then carries a texture record
    (manna.texsetup); None: an untextured scene, no record."""
    d, v = cfg["display"], cfg["visa"]
    w, h = int(d["width"]), int(d["height"])
    method = METHODS[v["shading"]]
    sub = None
    if method.subdivide:                    # dirty Phong: Gouraud on the mesh subdivided for this view
        mesh0, face_index0 = mesh, face_index
        mesh, parent, sub = subdivide_for_view(mesh, model, view, proj, w, h,
                                               float(v["dirty_phong_pixels"]), face_index)
        face_index = None
    local_viewer = bool(v["local_viewer"])
    # nothing after geometry reads the clip positions; the eye positions
    # only Gouraud (shade_values), Phong (side data) and the extension records
    need_eye = (method.interpolates == "lightness" or method.side_data or method.extension is not None
                or (tex_id is not None and tex_id != NO_TEXTURE))
    tris, win, st = geometry(mesh, model, view, proj, w, h, face_index, need_clip=False,
                             need_eye=need_eye)
    shade = shade_values(method, tris, lighting, local_viewer)
    _setup = fast_setup if FAST else setup
    packed, keep, sst = _setup(win, shade, width=w, height=h, mode=method.name,
                              hue_deg=float(cfg["scene"]["hue"] if hue is None else hue),
                              saturation=float(cfg["scene"]["saturation"] if saturation is None
                                               else saturation),
                              coloured=lighting.coloured, rm_index=rm_index,
                              layout=v["paramset_layout"], transp=transp_byte(transparency))
    st.update(sst)
    st["parameter_sets"] = int(len(packed))
    st["pset_source"] = tris.source[keep]    # mesh face of each parameter set
    side = None
    if method.side_data:
        side = phong_side_data(win[keep], tris.eye[keep], tris.normal[keep])
    if method.extension is not None:         # + extension record behind each parameter set
        packed, est = extend(method.extension, packed, win[keep], tris.normal[keep], tris.eye[keep],
                             lighting, local_viewer, v["paramset_layout"])
        st.update(est)
    if tex_id is not None:                   # + texture record (visa.texture.RECORD)
        uvv = None
        if tex_id != NO_TEXTURE:
            uvv = vertex_uv(tris.eye[keep], tris.source[keep], mesh, view @ model)
        rec, tst = texture_records(packed, win[keep], uvv, tex_id, v["paramset_layout"],
                                   v.get("texture_interp", "perspective") == "affine")
        packed = np.concatenate([packed, rec], axis=1)
        st.update(tst)
    if sub is not None:                      # per-face stats back to the original faces
        st.update(sub)
        fold_to_parents(st, parent, face_index0, len(mesh0.faces), v["paramset_layout"])
    return NodeOutput(packed, side, st, tris.normal[keep], win[keep])


def transp_byte(transparency: float) -> int:
    """The parameter set's transparency byte: 0 opaque .. 255 invisible."""
    return int(round(min(max(float(transparency), 0.0), 1.0) * 255))


#: per-face stats of node_frame (concatenated when parts are merged)
_PER_FACE = ("fate",)
#: stats merged by maximum, not sum
_MAX_STATS = ("subdiv_levels", "subdiv_capped", "ext_record_bytes")


def merge_outputs(outs, n_faces, record: int) -> NodeOutput:
    """One NodeOutput of consecutive parts (objects) of a face list:
    outs[i] is part i's output or None (culled as a whole: its faces get
    fate 2, outside, and count as object_culled); n_faces[i] its faces.
    Parameter sets in part order; pset_source and fate index the
    concatenated faces; record: bytes per row when no part has any."""
    live = [o for o in outs if o is not None]
    if len(live) == 1 and len(outs) == 1:
        return live[0]
    off = np.concatenate([[0], np.cumsum(n_faces)]).astype(np.int64)
    rec = live[0].packed.shape[1] if live else record
    packed = [o.packed for o in live]
    side = None
    if live and live[0].side is not None:
        side = np.concatenate([o.side for o in live])
    normals = [o.normals for o in live if o.normals is not None]
    wins = [o.win for o in live if o.win is not None]
    st: dict = {"object_culled": 0}
    src, fate = [], []
    for i, o in enumerate(outs):
        if o is None:
            fate.append(np.full(int(n_faces[i]), 2, np.int8))
            st["object_culled"] += int(n_faces[i])
            continue
        for k, v in o.stats.items():
            if k == "pset_source":
                src.append(np.asarray(v, np.int64) + off[i])
            elif k in _PER_FACE:
                fate.append(np.asarray(v))
            elif isinstance(v, (int, float, np.integer, np.floating)) and not isinstance(v, bool):
                st[k] = max(st.get(k, 0), v) if k in _MAX_STATS else st.get(k, 0) + v
    st["pset_source"] = np.concatenate(src) if src else np.zeros(0, np.int64)
    st["fate"] = np.concatenate(fate) if fate else np.zeros(0, np.int8)
    st["parameter_sets"] = int(len(st["pset_source"]))
    packed = np.concatenate(packed) if packed else np.zeros((0, rec), np.uint8)
    return NodeOutput(packed, side, st,
                      np.concatenate(normals) if normals else np.zeros((0, 3, 3)),
                      np.concatenate(wins) if wins else np.zeros((0, 3, 3)))
