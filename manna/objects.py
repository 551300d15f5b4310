"""The scene's objects: meshes, placement and animation, materials.

A scene is a list of objects ([[scene.objects]]), or the single mesh of
the [scene] section (one object; its model matrix is what it always was:
scene.transform, then the spin about camera.up through the world origin).

An object's model matrix at frame f:

    M(f) = S(f) . K(f) . T

T is its ``transform``; K(f) its keyframed transform (identity without
keys): between two keys the translation is interpolated linearly, the
rotation along the shorter great arc (quaternion slerp) and the stretch
of the polar decomposition (A = R S) linearly, at constant speed in the
frame number; before the first key and after the last, the object holds
the key.  S(f) is the spin: spin_deg_per_frame x f about spin_axis
(world), through the point the object's origin is placed at, so the
object turns in place.

Objects sharing a material table and lights share their reflectance
maps: each distinct (material, lights) pair is one *map set* (one map
under white light, three under coloured light).  MANNA sends an object's
triangles grouped by map set, in the order the sets first appear among
the objects, so that reflectance-map slots can be reloaded between
groups (manna.rmplan).

An object takes part in a channel's frame only if its bounding sphere
meets the channel's view frustum: MANNA's object-level cull, decided
before any of its triangles is transformed (what the frame *draws*;
only those objects' map sets get maps).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from visa import paramset
from visa.texture import object_specs, scene_textures

from .errors import MeshError

from .camera import rotation_about
from .mesh.mesh import Mesh
from .mesh.shapes import BUILTIN_SCENES, make_builtin, make_builtin_fixed
from .pipeline import NodeOutput, merge_outputs, node_frame
from .scene import FIT_RESOLUTION, load_scene_mesh, mesh_file, model_at

#: relative margin of the bounding-sphere cull (floating-point slack)
CULL_MARGIN = 1e-6


@dataclass
class SceneObject:
    index: int
    mesh: Mesh
    hue: float
    saturation: float
    material: dict                  # ka, kd, ks, shininess
    transparency: float = 0.0
    lights: list | None = None      # the object's own lights (None: scene.lights)
    transform: np.ndarray = field(default_factory=lambda: np.eye(4))
    spin: float = 0.0
    spin_axis: tuple = (0.0, 1.0, 0.0)
    key_frames: np.ndarray | None = None    # (K,) frames
    key_mats: np.ndarray | None = None      # (K, 4, 4)
    single: bool = False            # the [scene] single-mesh form
    tex_id: int | None = None       # texture id in a textured scene (visa.texture), else None
    centre: np.ndarray = None       # bounding sphere, model space
    radius: float = 0.0

    def __post_init__(self):
        p = self.mesh.positions
        if len(p):
            # huge coordinates may overflow to inf: then no sphere test (always drawn)
            with np.errstate(over="ignore", invalid="ignore"):
                lo, hi = p.min(axis=0), p.max(axis=0)
                self.centre = 0.5 * lo + 0.5 * hi
                self.radius = float(np.sqrt(((p - self.centre) ** 2).sum(axis=1).max()))
        else:
            self.centre, self.radius = np.zeros(3), 0.0

    def model_at(self, cfg: dict, f: int) -> np.ndarray:
        if self.single:
            return model_at(cfg, f)
        m = self.transform
        if self.key_frames is not None:
            m = keyed_transform(self.key_frames, self.key_mats, f) @ m
        if self.spin:
            p = m[:3, 3].copy()
            to, back = np.eye(4), np.eye(4)
            to[:3, 3], back[:3, 3] = p, -p
            m = to @ rotation_about(self.spin_axis, self.spin * f) @ back @ m
        return m

    def map_set(self) -> tuple:
        """What its reflectance maps depend on besides the view: the
        material and the lights."""
        mat = tuple(float(self.material[k]) for k in ("ka", "kd", "ks", "shininess"))
        lights = None if self.lights is None else tuple(
            (tuple(lt["direction"]), tuple(lt.get("color", (1.0, 1.0, 1.0)))) for lt in self.lights)
        return mat, lights


# --------------------------------------------------------------------------
# keyframed transforms

def _quat(r: np.ndarray) -> np.ndarray:
    """Unit quaternion (w, x, y, z) of a rotation matrix."""
    t = np.trace(r)
    if t > 0:
        s = math.sqrt(t + 1.0) * 2
        q = [0.25 * s, (r[2, 1] - r[1, 2]) / s, (r[0, 2] - r[2, 0]) / s, (r[1, 0] - r[0, 1]) / s]
    else:
        i = int(np.argmax(np.diag(r)))
        j, k = (i + 1) % 3, (i + 2) % 3
        s = math.sqrt(1.0 + r[i, i] - r[j, j] - r[k, k]) * 2
        q = [0.0] * 4
        q[0] = (r[k, j] - r[j, k]) / s
        q[1 + i] = 0.25 * s
        q[1 + j] = (r[j, i] + r[i, j]) / s
        q[1 + k] = (r[k, i] + r[i, k]) / s
    q = np.array(q)
    return q / np.linalg.norm(q)


def _rot(q: np.ndarray) -> np.ndarray:
    w, x, y, z = q
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                     [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                     [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])


def _slerp(a: np.ndarray, b: np.ndarray, s: float) -> np.ndarray:
    d = float(np.dot(a, b))
    if d < 0:                 # the shorter arc
        b, d = -b, -d
    if d > 0.9995:
        q = a + s * (b - a)
        return q / np.linalg.norm(q)
    th = math.acos(min(d, 1.0))
    return (math.sin((1 - s) * th) * a + math.sin(s * th) * b) / math.sin(th)


def polar(a: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """A = R S with R a rotation (det +1) and S symmetric (negated for a
    mirroring A)."""
    u, sig, vt = np.linalg.svd(a)
    r = u @ vt
    if np.linalg.det(r) < 0:
        r = -r
    return r, r.T @ a


def keyed_transform(frames: np.ndarray, mats: np.ndarray, f: float) -> np.ndarray:
    """The keys' transform at frame f (see the module docstring)."""
    if f <= frames[0] or len(frames) == 1:
        return mats[0].copy()
    if f >= frames[-1]:
        return mats[-1].copy()
    i = int(np.searchsorted(frames, f, side="right")) - 1
    s = (f - frames[i]) / (frames[i + 1] - frames[i])
    (ra, sa), (rb, sb) = polar(mats[i][:3, :3]), polar(mats[i + 1][:3, :3])
    m = np.eye(4)
    m[:3, :3] = _rot(_slerp(_quat(ra), _quat(rb), s)) @ ((1 - s) * sa + s * sb)
    m[:3, 3] = (1 - s) * mats[i][:3, 3] + s * mats[i + 1][:3, 3]
    return m


# --------------------------------------------------------------------------
# the scene

class Scene:
    """The objects of a run, their combined mesh (one face list for
    dealing faces to the MANNA nodes) and their map sets."""

    def __init__(self, objects: list[SceneObject]):
        self.objects = objects
        self.single = len(objects) == 1 and objects[0].single
        sets, self.set_of = [], []
        for o in objects:
            k = o.map_set()
            if k not in sets:
                sets.append(k)
            self.set_of.append(sets.index(k))
        self.n_sets = len(sets)
        #: objects in send order: by map set (first appearance), then index
        self.order = sorted(range(len(objects)), key=lambda i: (self.set_of[i], i))
        if self.single:
            self.mesh = objects[0].mesh
        else:
            pos, nrm, faces, off = [], [], [], 0
            for o in objects:
                pos.append(o.mesh.positions)
                nrm.append(o.mesh.normals)
                faces.append(o.mesh.faces.astype(np.int64) + off)
                off += o.mesh.n_vertices
            uv = None      # texture coordinates where any object has them (zeros elsewhere)
            if any(o.mesh.uv is not None for o in objects):
                uv = np.concatenate([o.mesh.uv if o.mesh.uv is not None else np.zeros((o.mesh.n_faces, 3, 2))
                                     for o in objects])
            self.mesh = Mesh(np.concatenate(pos), np.concatenate(nrm), np.concatenate(faces),
                             f"{len(objects)} objects: " + ", ".join(o.mesh.name for o in objects), uv)
        counts = np.array([o.mesh.n_faces for o in objects], np.int64)
        self.face_start = np.concatenate([[0], np.cumsum(counts)])
        self.face_object = np.repeat(np.arange(len(objects)), counts)
        rank = np.empty(len(objects), np.int64)
        rank[self.order] = np.arange(len(objects))
        #: per face of the combined mesh: its object's place in the send order
        self.face_rank = rank[self.face_object]

    def models(self, cfg: dict, f: int) -> list[np.ndarray]:
        return [o.model_at(cfg, f) for o in self.objects]

    def posed(self, cfg: dict, f: int) -> tuple[Mesh, np.ndarray]:
        """(mesh, model matrix) of frame f for looking at the whole scene
        at once (why a frame draws little): the single mesh and its model,
        or every object's vertices placed in world space and the identity."""
        if self.single:
            return self.mesh, self.objects[0].model_at(cfg, f)
        pos = []
        for o, m in zip(self.objects, self.models(cfg, f)):
            with np.errstate(all="ignore"):
                h = o.mesh.positions @ m[:3, :3].T + m[:3, 3]
                w = o.mesh.positions @ m[3, :3] + m[3, 3]
                pos.append(h if np.all(w == 1.0) else h / w[:, None])
        return Mesh(np.concatenate(pos), self.mesh.normals, self.mesh.faces, self.mesh.name), np.eye(4)

    def drawn(self, models, view, proj) -> np.ndarray:
        """Per object: its bounding sphere meets the frustum."""
        return np.array([sphere_in_frustum(o.centre, o.radius, m, view, proj)
                         for o, m in zip(self.objects, models)], bool)


def sphere_in_frustum(centre, radius, model, view, proj) -> bool:
    """False only if the sphere (model space) lies wholly outside one of
    the six clip planes -w <= x, y, z <= w (manna.clip), so that every
    triangle inside it is rejected there."""
    model = np.asarray(model, np.float64)
    if not np.array_equal(model[3], [0.0, 0.0, 0.0, 1.0]):
        return True                           # projective model: no sphere test
    if not (np.isfinite(centre).all() and math.isfinite(radius) and np.isfinite(model).all()):
        return True
    with np.errstate(over="ignore", invalid="ignore"):
        c = model[:3, :3] @ centre + model[:3, 3]
        r = radius * float(np.linalg.norm(model[:3, :3], 2))
        pv = np.asarray(proj, np.float64) @ np.asarray(view, np.float64)
    if not (np.isfinite(c).all() and math.isfinite(r) and np.isfinite(pv).all()):
        return True
    with np.errstate(over="ignore", invalid="ignore"):
        for axis in range(3):
            for sign in (1.0, -1.0):
                pl = pv[3] + sign * pv[axis]
                n = float(np.linalg.norm(pl[:3]))
                if n == 0.0:
                    continue
                d = (float(pl[:3] @ c) + pl[3]) / n
                if d < -r * (1.0 + CULL_MARGIN) - CULL_MARGIN * (abs(pl[3]) / n + 1e-12):
                    return False
    return True


def build_scene(cfg: dict, view: np.ndarray, proj: np.ndarray, mesh: Mesh | None = None) -> Scene:
    """The config's objects; (view, proj): the camera built-in shapes are
    sized for.  mesh: the single-mesh form's mesh, already loaded."""
    scene = _build_scene(cfg, view, proj, mesh)
    specs, ids = scene_textures(cfg)
    if specs:                       # a textured scene: every object's texture id
        for o, tid, s in zip(scene.objects, ids, object_specs(cfg)):
            o.tex_id = tid
            if s is not None and o.mesh.uv is None and o.mesh.n_faces:
                key = "scene." if o.single else f"scene.objects[{o.index}]."
                what = "texture" if s.texture else "bump"
                raise MeshError(f"{key}{what}: the mesh {o.mesh.name!r} has no texture coordinates "
                                "(OBJ vt with f v/vt/vn, or PLY u v / s t)")
    return scene


def _build_scene(cfg: dict, view: np.ndarray, proj: np.ndarray, mesh: Mesh | None = None) -> Scene:
    sc = cfg["scene"]
    objs = sc.get("objects") or []
    if not objs:
        if mesh is None:
            mesh = load_scene_mesh(cfg, view, proj)
        return Scene([SceneObject(0, mesh, float(sc["hue"]), float(sc["saturation"]),
                                  dict(sc["material"]), single=True)])
    files: dict[str, Mesh] = {}
    out = []
    d = cfg["display"]
    for i, o in enumerate(objs):
        t = np.eye(4) if o.get("transform") is None else np.asarray(o["transform"], np.float64)
        keys = o.get("keys") or []
        kf = km = None
        if keys:
            kf = np.array([k["frame"] for k in keys], np.float64)
            km = np.array([k["transform"] for k in keys], np.float64)
        obj = SceneObject(i, Mesh.empty(o["mesh"]), float(o["hue"]), float(o["saturation"]),
                          dict(o["material"]), float(o["transparency"]), o.get("lights"), t,
                          float(o["spin_deg_per_frame"]), tuple(o["spin_axis"]), kf, km)
        name = o["mesh"]
        if name in BUILTIN_SCENES:
            obj.mesh = make_builtin(name, polygon_pixels=float(sc["polygon_pixels"]), view=view,
                                    proj=proj, width=d["width"], height=d["height"],
                                    model=obj.model_at(cfg, 0))
        else:
            if name not in files:
                files[name] = mesh_file(name)
            obj.mesh = files[name]
        obj.__post_init__()
        out.append(obj)
    return Scene(out)


def _cube(centre: np.ndarray, r: float) -> np.ndarray:
    """The corners of the cube of half side r about centre (it holds the
    ball of radius r)."""
    s = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)], np.float64)
    return centre + r * s


def object_points(cfg: dict) -> np.ndarray:
    """World-space points whose hull holds every object in every frame
    (camera.fit = "auto" with [[scene.objects]]; manna.scene.framed_camera).

    u = T q are an object's vertices under its transform (a built-in shape
    at manna.scene.FIT_RESOLUTION).  Without keys or spin: the points u
    themselves.  Spin alone: the cube about the pivot T's origin holding
    the ball the vertices sweep.  With keys K_k = (t_k, A_k): at frame f
    a vertex lies within sigma + tau of the interpolated translation t(f)
    (sigma = max_k |A_k (u - T's origin)|, tau = max_k |A_k T's origin|:
    the interpolated stretch is no longer than the keys' and the spin keeps
    the distance to the pivot), and t(f) is linear between keys: the cubes
    of half side sigma + tau about every t_k; keys that only translate: the
    points (spin: the cubes of half side sigma about the pivots) at every
    key.  Conservative: a keyed or spinning object is framed a little
    loosely."""
    pts = []
    for o in cfg["scene"]["objects"]:
        name = o["mesh"]
        mesh = make_builtin_fixed(name, FIT_RESOLUTION) if name in BUILTIN_SCENES else mesh_file(name)
        used = np.zeros(len(mesh.positions), bool)
        used[mesh.faces.ravel()] = True
        t = np.eye(4) if o.get("transform") is None else np.asarray(o["transform"], np.float64)
        with np.errstate(all="ignore"):
            w = mesh.positions[used] @ t[3, :3] + t[3, 3]
            u = mesh.positions[used] @ t[:3, :3].T + t[:3, 3]
            if not np.all(w == 1.0):
                u = u / w[:, None]
            u = u[np.isfinite(u).all(axis=1)]
            if not len(u):
                continue
            piv = t[:3, 3]
            keys = o.get("keys") or []
            spin = float(o["spin_deg_per_frame"])
            if not keys:
                pts.append(_cube(piv, float(np.linalg.norm(u - piv, axis=1).max())) if spin else u)
                continue
            km = np.array([k["transform"] for k in keys], np.float64)
            sig = max(float(np.linalg.norm((u - piv) @ k[:3, :3].T, axis=1).max()) for k in km)
            if all(np.array_equal(k[:3, :3], km[0][:3, :3]) for k in km):
                # keys that only translate: the poses' hull holds the motion
                a = km[0][:3, :3]
                pts += [_cube(a @ piv + k[:3, 3], sig) if spin else u @ a.T + k[:3, 3] for k in km]
                continue
            tau = max(float(np.linalg.norm(k[:3, :3] @ piv)) for k in km)
            pts += [_cube(k[:3, 3], sig + tau) for k in km]
    if not pts:
        return np.zeros((0, 3))
    p = np.concatenate(pts)
    return p[np.isfinite(p).all(axis=1)]


# --------------------------------------------------------------------------
# one channel's frame of (a share of) the scene

@dataclass
class ChannelScene:
    """What MANNA needs of one channel in one frame: the view, the
    lighting of each map set in eye space, which objects it draws and the
    RM slot (RM index) and phase of each drawn set (manna.rmplan)."""
    name: str
    view: np.ndarray
    proj: np.ndarray
    lightings: list                 # per map set
    drawn: np.ndarray               # per object
    slot: dict = field(default_factory=dict)
    phase: dict = field(default_factory=dict)
    n_phases: int = 1


def parts_frame(parts, scene: Scene, cfg: dict, ch: ChannelScene, models) -> tuple[NodeOutput, np.ndarray]:
    """Geometry and setup of consecutive parts [(object index, mesh)] (in
    send order) for one channel: the merged output and each part's number
    of parameter sets.  A part of an object the channel does not draw is
    not processed."""
    outs, counts = [], []
    for oi, mesh in parts:
        o = scene.objects[oi]
        if not ch.drawn[oi]:
            outs.append(None)
            counts.append(0)
            continue
        sid = scene.set_of[oi]
        out = node_frame(mesh, cfg, ch.lightings[sid], models[oi], ch.view, ch.proj,
                         rm_index=ch.slot.get(sid, 0), hue=o.hue, saturation=o.saturation,
                         transparency=o.transparency, tex_id=o.tex_id)
        outs.append(out)
        counts.append(len(out.packed))
    rec = paramset.record_size(cfg["visa"]["paramset_layout"])
    merged = merge_outputs(outs, [m.n_faces for _, m in parts], rec)
    return merged, np.array(counts, np.int64)


def pset_phases(parts, scene: Scene, ch: ChannelScene, counts) -> np.ndarray:
    """The phase of each parameter set of a parts_frame output."""
    ph = [ch.phase.get(scene.set_of[oi], 0) for oi, _ in parts]
    return np.repeat(np.array(ph, np.int64), counts)
