"""Helpers of the tests that pin the architectures, scenes, checkpoints
and traces at their boundaries (tests/test_pin_*.py, issue 27): scenes
placed by hand in pixels, `mannavisa run --embedded` in this process, and
its outputs read back (stats.json, trace.json, the PNGs).

They talk to the program only through its command line and its files,
so they hold whatever the run's internals become.

The camera of every hand-placed scene: eye (0, 0, 1) looking at the
origin, up +y, 90 degrees vertical field of view, no framing.  A point
(x, y, z) then lands at pixel (W/2 (1 + x / (a d)), H/2 (1 - y / d)),
d = 1 - z, a = W / H, y down; `world` inverts that.
"""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np

import runutil as U
from visa import fixedpoint as fx
from visa import paramset as ps
from mannavisa import cli

CAMERA = ("camera.fit='off'", "camera.eye=[0,0,1]", "camera.target=[0,0,0]", "camera.up=[0,1,0]",
          "camera.fov_y=90", "camera.near=0.05", "camera.far=10")
W, H = 64, 48
DISPLAY = (f"display.width={W}", f"display.height={H}")
PS = 10 ** 12


def world(px, py, z, w=W, h=H):
    """The point at depth z (eye at z = 1) that lands on pixel position (px, py)."""
    d = 1.0 - z
    return ((2.0 * px / w - 1.0) * (w / h) * d, (1.0 - 2.0 * py / h) * d, z)


def write_obj(path: Path, tris, normals=None, back=()) -> Path:
    """An OBJ of separate triangles given as [(3 world points)], in this
    order (face i is the i-th triangle), wound to face the eye (+z), but
    for the faces listed in `back` (wound away: culled); each triangle's
    vertex normal its own (default +z)."""
    lines = ["# tests/pinutil.py: hand-placed triangles"]
    back = set(back)
    for i, t in enumerate(tris):
        p = np.asarray(t, np.float64)
        if (np.cross(p[1] - p[0], p[2] - p[0])[2] < 0) != (i in back):
            p = p[[0, 2, 1]]
        lines += [f"v {float(x)!r} {float(y)!r} {float(z)!r}" for x, y, z in p]
    nrm = [(0.0, 0.0, 1.0)] * len(tris) if normals is None else normals
    for n in nrm:
        n = np.asarray(n, np.float64) / np.linalg.norm(n)
        lines += [f"vn {float(n[0])!r} {float(n[1])!r} {float(n[2])!r}"] * 3
    for i in range(len(tris)):
        a = 3 * i + 1
        lines.append(f"f {a}//{a} {a + 1}//{a + 1} {a + 2}//{a + 2}")
    path.write_text("\n".join(lines) + "\n")
    return path


def rect_tris(x0, y0, x1, y1, z, nx=1, ny=1):
    """The pixel rectangle [x0, x1] x [y0, y1] at depth z as 2 nx ny triangles."""
    xs, ys = np.linspace(x0, x1, nx + 1), np.linspace(y0, y1, ny + 1)
    out = []
    for i in range(nx):
        for j in range(ny):
            a, b = world(xs[i], ys[j], z), world(xs[i + 1], ys[j], z)
            c, d = world(xs[i + 1], ys[j + 1], z), world(xs[i], ys[j + 1], z)
            out += [(a, b, c), (a, c, d)]
    return out


def pixel_tri(x0, y0, x1, y1, z=0.0):
    """A triangle whose bounding box is the pixel box [x0, x1] x [y0, y1]."""
    return (world(x0, y0, z), world(x1, y0, z), world(x0, y1, z))


class Out:
    """A finished run's directory: stats, trace events, images."""

    def __init__(self, d: Path):
        self.dir = Path(d)
        self.stats = json.loads((self.dir / "stats.json").read_text())
        tp = self.dir / "trace.json"
        self.events = json.loads(tp.read_text())["traceEvents"] if tp.exists() else []
        self.procs = {e["pid"]: e["args"]["name"] for e in self.events if e["name"] == "process_name"}
        self.threads = {(e["pid"], e["tid"]): e["args"]["name"] for e in self.events
                        if e["name"] == "thread_name"}

    def slices(self, group: str, track: str | None = None, name: str | None = None) -> list[dict]:
        """The complete events (ph X) of a trace group [and track, name],
        in file order, with ts and dur as integer picoseconds (t0, t1)."""
        out = []
        for e in self.events:
            if e["ph"] != "X" or self.procs[e["pid"]] != group:
                continue
            if track is not None and self.threads[e["pid"], e["tid"]] != track:
                continue
            if name is not None and e["name"] != name:
                continue
            t0 = us_to_ps(e["ts"])
            out.append({**e, "t0": t0, "t1": t0 + us_to_ps(e["dur"]),
                        "track": self.threads[e["pid"], e["tid"]]})
        return out

    def image(self, name: str) -> bytes:
        return (self.dir / name).read_bytes()

    def pixels(self) -> dict:
        return U.read_pngs(self.dir)


def us_to_ps(v) -> int:
    """A trace time (exact decimal microseconds, 6 places at most) as ps."""
    s = repr(v) if isinstance(v, float) else str(v)
    if "e" in s or "E" in s:
        return int(round(float(v) * 10 ** 6))
    a, _, b = s.partition(".")
    assert len(b) <= 6, s
    return int(a) * 10 ** 6 + int((b + "000000")[:6]) * (1 if not a.startswith("-") else -1)


def run(out: Path, *sets, config="mono", frames=1, trace=True, extra=()) -> Out:
    """`mannavisa run CONFIG --embedded` in this process (config None: the
    defaults); its outputs."""
    cfgp = [] if config is None else [config if str(config).endswith(".toml") else U.config(config)]
    argv = ["run", *map(str, cfgp), "--out", str(out), "--embedded", "--frames", str(frames),
            *U.sets(*sets), *(["--trace"] if trace else []), *extra]
    rc = cli.main(argv)
    assert rc == 0, argv
    return Out(out)


def write_mesh(path: Path, verts, faces, normal=(0.0, 0.0, 1.0), back=()) -> Path:
    """An OBJ of shared vertices (world points) and faces (vertex indices
    from 0, wound to face +z but for the faces listed in `back`), every
    vertex normal `normal`."""
    back = set(back)
    lines = ["# tests/pinutil.py: a hand-placed mesh"]
    lines += [f"v {float(x)!r} {float(y)!r} {float(z)!r}" for x, y, z in verts]
    n = np.asarray(normal, np.float64) / np.linalg.norm(normal)
    lines.append(f"vn {float(n[0])!r} {float(n[1])!r} {float(n[2])!r}")
    for j, f in enumerate(faces):
        p = np.asarray([verts[i] for i in f], np.float64)
        if (np.cross(p[1] - p[0], p[2] - p[0])[2] < 0) != (j in back):
            f = (f[0], f[2], f[1])
        lines.append("f " + " ".join(f"{i + 1}//1" for i in f))
    path.write_text("\n".join(lines) + "\n")
    return path


def strip(quads: int, x0=4.0, x1=60.0, y0=20.0, y1=28.0, z=0.0):
    """A strip of `quads` quads along x in pixels: 2 (quads + 1) shared
    vertices, 2 quads triangles (quad q: faces 2q, 2q + 1)."""
    xs = np.linspace(x0, x1, quads + 1)
    verts = [world(x, y, z) for x in xs for y in (y0, y1)]
    faces = []
    for q in range(quads):
        a, b, c, d = 2 * q, 2 * q + 2, 2 * q + 3, 2 * q + 1
        faces += [(a, b, c), (a, c, d)]
    return verts, faces


def rect_pset(x0, y0, x1, y1, z=1000):
    """One parameter set: the rectangle [x0, x1) x [y0, y1) (vertical edges,
    n1 = its rows), Gouraud, constant z."""
    one = fx.X_ONE
    f = {k: np.zeros(1, np.int64) for k in ps.FIELDS}
    for k in ("n", "dndx", "dndy"):
        f[k] = np.zeros((1, 3), np.int64)
    f["ctrl"][0] = 1 | ps.ZTEST_BIT | ps.ZWRITE_BIT | ps.RGBWRITE_BIT
    f["y0"][0], f["n1"][0] = y0, y1 - y0
    f["xl"][0], f["xr"][0] = x0 * one + one // 2, x1 * one + one // 2
    f["xm"][0] = f["xl"][0]
    f["xref"][0] = x0
    f["z"][0] = z << fx.Z_FRAC_BITS
    return f
