"""Emulator throughput against an OpenGL (llvmpipe) reference, one table.

    python benchmarks/run.py [--out DIR] [--repeats N] [--quick]

For every scene (built-in sphere at 15-pixel polygons, torus, spheres; the
Stanford bunny and the Utah teapot scaled to a unit sphere) at 1280x1024
(--quick: 640x512) and every shading mode the emulator runs (the choices of
mannavisa.config.SCHEMA["visa.shading"]; a mode that raises on a small probe
scene is skipped and said so):

File meshes are scaled to a unit bounding sphere (scene.transform) and
seen from (0, 0, 2.4); the built-ins use the default camera.

* emulator: mannavisa.system.driver.render_frames(cfg, frames=N+1), the full
  single-process pipeline.  Frame 0 is the warm-up (numba, reflectance map);
  the figure is the median of the per-frame wall times of frames 1..N
  (stats "wall_s": RM update, geometry + setup, VISA rendering, buffer
  swap), so mesh loading / tessellation is excluded.
* GL: benchmarks/glref.py, the same mesh and matrices, per-pixel Phong in a
  fragment shader; median of N frames of clear + draw + glFinish (context,
  compilation and upload excluded; readback reported separately in the CSV).

The two are measured right after each other per row, so the ratio
(emulator / llvmpipe) is the figure to compare across machines and runs.
Writes DIR/bench.csv (default DIR: ./bench-results).
"""
from __future__ import annotations

import argparse
import csv
import os
import statistics
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

import glref  # noqa: E402

from manna.channels import channels  # noqa: E402
from manna.mesh import load_mesh  # noqa: E402
from manna.scene import model_at  # noqa: E402
from mannavisa import config as mconfig  # noqa: E402
from mannavisa.system.driver import render_frames  # noqa: E402

MESH_DIR = HERE.parents[1] / "shared" / "data" / "meshes"

# (name, scene.mesh, extra scene keys); built-ins with the default camera
SCENES = [
    ("sphere", "sphere", {"polygon_pixels": 15.0}),
    ("torus", "torus", {}),
    ("spheres", "spheres", {}),
    ("bunny", "stanford-bunny.obj", {}),
    ("teapot", "teapot.obj", {}),
]
# file meshes are scaled to a unit bounding sphere and viewed from closer
FILE_CAMERA = {"eye": [0.0, 0.0, 2.4], "target": [0.0, 0.0, 0.0]}

COLUMNS = ["scene", "mode", "triangles", "covered_px", "wall_ms", "tris_per_s", "px_per_s",
           "gl_ms", "ratio"]
HEADERS = ["scene", "mode", "triangles (param sets)", "covered px", "wall ms/frame",
           "triangles/s", "covered px/s", "llvmpipe ms/frame", "ratio emu/GL"]
EXTRA = ["mesh_triangles", "width", "height", "repeats", "first_frame_ms", "gl_readback_ms",
         "gl_covered_px", "pixels_written"]


def shading_modes() -> list[str]:
    """The choices of visa.shading, from the schema's one_of constraint."""
    key = mconfig.SCHEMA["visa.shading"]
    text = getattr(key.check, "text", "")
    if text.startswith("one of "):
        return text[len("one of "):].split("|")
    return list(getattr(mconfig, "SHADINGS", ("reflectance-map", "phong", "gouraud")))


def probe(mode: str) -> str | None:
    """None if the mode renders a small scene, else why not.  Also the
    warm-up: compiles (or loads from the numba cache) the kernels."""
    cfg = mconfig.config_from_dict({"visa": {"shading": mode}, "display": {"width": 96, "height": 80},
                                    "camera": {"fit": "off"}})
    try:
        render_frames(cfg, frames=1)
    except Exception as e:  # NotImplementedError or a failure: skip the mode
        return f"{type(e).__name__}: {e}"
    return None


def scene_cfg(mesh: str, extra: dict, mode: str, size) -> dict:
    scene = {"mesh": mesh, **extra}
    if mesh.endswith((".obj", ".ply")):
        path = MESH_DIR / mesh
        if not path.exists():
            raise FileNotFoundError(f"{mesh} not found in ../shared/data/meshes")
        scene["mesh"] = str(path)
        scene["transform"] = glref.unit_transform(load_mesh(path).positions)
    d = {"scene": scene, "visa": {"shading": mode}, "display": {"width": size[0], "height": size[1]}}
    # the default camera as given (camera.fit = "off"), as the rows so far were measured
    d["camera"] = dict(FILE_CAMERA) if "transform" in scene else {"fit": "off"}
    return mconfig.config_from_dict(d, source=f"<bench {mesh} {mode}>")


def bench_row(name: str, cfg: dict, repeats: int, gl_ok: bool) -> dict:
    images, per_frame, mesh = render_frames(cfg, frames=repeats + 1)
    walls = [pf["mono"]["wall_s"] for pf in per_frame[1:]]
    last = per_frame[-1]["mono"]
    img = images["mono"]
    wall = statistics.median(walls)
    covered = int(img.any(axis=-1).sum())   # lightness >= ka > 0 on every lit pixel
    row = {
        "scene": name, "mode": cfg["visa"]["shading"],
        "triangles": int(last["parameter_sets"]), "covered_px": covered,
        "wall_ms": wall * 1e3,
        "tris_per_s": last["parameter_sets"] / wall, "px_per_s": covered / wall,
        "mesh_triangles": int(mesh.n_faces),
        "width": cfg["display"]["width"], "height": cfg["display"]["height"], "repeats": repeats,
        "first_frame_ms": per_frame[0]["mono"]["wall_s"] * 1e3,
        "pixels_written": int(last.get("pixels_written", 0)),
        "gl_ms": float("nan"), "ratio": float("nan"), "gl_readback_ms": float("nan"),
        "gl_covered_px": 0,
    }
    if gl_ok:
        ch = channels(cfg)[0]
        g = glref.time_gl(cfg, repeats, inputs=(mesh, model_at(cfg, 0), ch.view, ch.proj))
        row.update(gl_ms=g["draw_ms"], gl_readback_ms=g["readback_ms"], gl_covered_px=g["covered"],
                   ratio=row["wall_ms"] / g["draw_ms"])
    return row


def _fmt(v) -> str:
    if isinstance(v, float):
        if v != v:
            return "-"
        if abs(v) >= 1e5:
            return f"{v:.3g}"
        return f"{v:.1f}" if abs(v) >= 10 else f"{v:.2f}"
    return str(v)


def table(rows: list[dict]) -> str:
    cells = [HEADERS] + [[_fmt(r[c]) for c in COLUMNS] for r in rows]
    widths = [max(len(line[i]) for line in cells) for i in range(len(COLUMNS))]
    out = []
    for k, line in enumerate(cells):
        out.append("  ".join(s.ljust(w) if i < 2 else s.rjust(w) for i, (s, w) in enumerate(zip(line, widths))))
        if k == 0:
            out.append("  ".join("-" * w for w in widths))
    return "\n".join(out)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", default="bench-results", help="directory for bench.csv (default ./bench-results)")
    ap.add_argument("--repeats", type=int, default=None, help="timed frames per row (default 5, --quick 3)")
    ap.add_argument("--quick", action="store_true", help="640x512 instead of 1280x1024, 3 repeats")
    ap.add_argument("--scenes", default=None, help="comma-separated subset of scenes (default all)")
    ap.add_argument("--modes", default=None, help="comma-separated subset of shading modes (default all)")
    args = ap.parse_args(argv)
    repeats = args.repeats if args.repeats is not None else (3 if args.quick else 5)
    if repeats < 1:
        ap.error("--repeats must be >= 1")
    size = (640, 512) if args.quick else (1280, 1024)

    gl_ok = glref.gl_available()
    print(f"# {size[0]}x{size[1]}, median of {repeats} frames after one warm-up frame; "
          f"{os.cpu_count()} CPUs; GL: {glref.renderer_name() if gl_ok else 'unavailable (moderngl/EGL)'}"
          f"{' LP_NUM_THREADS=' + os.environ['LP_NUM_THREADS'] if 'LP_NUM_THREADS' in os.environ else ''}",
          flush=True)
    modes = []
    want = None if args.modes is None else set(args.modes.split(","))
    for mode in shading_modes():
        if want is not None and mode not in want:
            continue
        why = probe(mode)
        if why is None:
            modes.append(mode)
        else:
            print(f"# skipping shading mode {mode}: {why}", flush=True)

    rows = []
    t0 = time.perf_counter()
    scenes = [sc for sc in SCENES if args.scenes is None or sc[0] in args.scenes.split(",")]
    for name, mesh, extra in scenes:
        for mode in modes:
            try:
                cfg = scene_cfg(mesh, extra, mode, size)
                rows.append(bench_row(name, cfg, repeats, gl_ok))
            except FileNotFoundError as e:
                print(f"# skipping scene {name}: {e}", flush=True)
                break
            except Exception as e:
                print(f"# skipping {name}/{mode}: {type(e).__name__}: {e}", flush=True)
            else:
                r = rows[-1]
                print(f"# {name:8s} {mode:16s} {r['wall_ms']:9.1f} ms  GL {_fmt(r['gl_ms'])} ms", flush=True)
    print()
    print(table(rows))
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    with open(out / "bench.csv", "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=COLUMNS + EXTRA)
        w.writeheader()
        for r in rows:
            w.writerow({k: (f"{v:.6g}" if isinstance(v, float) else v) for k, v in r.items()})
    print(f"\n# wrote {out / 'bench.csv'} ({time.perf_counter() - t0:.0f} s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
