"""CPU per frame of the stereo bunny run, by part and by rank.

docs/performance.md, "One bunny frame currently needs about 150 ms of CPU"
and "Per-rank CPU with --np 2".  The case is benchmarks/realtime.py's
bunny (stereo, 1280 x 1024 per eye, 10 frames, spinning).

* by part: `mannavisa.system.run.run` in one process under cProfile; the
  time inside each part's functions (cumulative, so a part includes what
  it calls), per frame: VISA kernel (render_batch), MANNA
  (MannaNode.frame_table), the network model (NetworkModel.simulate), wire
  encoding and decoding with validation (encode_envelope,
  decode_envelope, payload_of), composite.  The PNG files are written by
  a background thread cProfile does not see: their cost is timed apart,
  png_bytes of the last frame's three images (and zlib's deflate in it);
* by rank: `mannavisa run --np 2` with --frames 10 and --frames 30, each
  rank's user + system CPU read at its exit (a sitecustomize hook records
  os.times()); (30-frame - 10-frame) / 20 per frame, so start-up cancels.

    python benchmarks/frame_cpu.py                 # both (a few minutes)
    python benchmarks/frame_cpu.py --only parts
"""
from __future__ import annotations

import argparse
import cProfile
import json
import os
import pstats
import subprocess
import sys
import tempfile
import time
import zlib
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
sys.path.insert(0, str(HERE))

import realtime  # noqa: E402  (the bunny case's settings)

PARTS = {
    "VISA kernel (render_batch)": [("kernel.py", "render_batch")],
    "MANNA (frame_table)": [("node.py", "frame_table")],
    "network model (simulate)": [("links.py", "simulate")],
    "wire encoding": [("wire.py", "encode_envelope")],
    "wire decoding and validation": [("wire.py", "decode_envelope"), ("protocol.py", "payload_of")],
    "composite": [("frames.py", "composite")],
}

_HOOK = """
import atexit, json, os
if "PMI_RANK" in os.environ and os.environ.get("FRAME_CPU_DIR"):
    def _dump():
        t = os.times()
        with open(os.path.join(os.environ["FRAME_CPU_DIR"], "rank%s.json" % os.environ["PMI_RANK"]), "w") as f:
            json.dump({"user": t.user, "system": t.system}, f)
    atexit.register(_dump)
"""


def bunny_sets() -> list[str]:
    cfg, extra = realtime.CASES["bunny"]
    extra = [*extra, "--set", f"scene.mesh={ROOT.parent / realtime.BUNNY_MESH}"]
    sets = [extra[i + 1] for i in range(len(extra) - 1) if extra[i] == "--set"]
    return [str(ROOT / cfg), *sets]


def parts(frames: int = 10) -> dict:
    import numpy as np
    from PIL import Image
    from mannavisa.config import load_config
    from mannavisa import output
    from mannavisa.output import png_bytes
    from mannavisa.system.run import run
    from network.host.transport import InprocTransport
    cfgpath, *sets = bunny_sets()
    cfg = load_config(cfgpath, sets)
    with tempfile.TemporaryDirectory() as d:
        run(cfg, InprocTransport(), frames=1, out_dir=Path(d) / "warm")          # compile, caches
        prof = cProfile.Profile()
        out = Path(d) / "out"
        out.mkdir()
        prof.enable()
        run(cfg, InprocTransport(), frames=frames, out_dir=out)
        prof.disable()
        imgs = [np.asarray(Image.open(p).convert("RGB")) for p in sorted(out.glob(f"frame{frames - 1:04d}-*.png"))]
    st = pstats.Stats(prof)
    res = {"frames": frames, "total_ms_per_frame": 1e3 * st.total_tt / frames}
    png, deflate = [], []
    spent = [0.0]
    real = zlib.compress

    def timed(*a, **k):                   # zlib's deflate inside png_bytes
        t = time.perf_counter()
        try:
            return real(*a, **k)
        finally:
            spent[0] += time.perf_counter() - t
    output.zlib.compress = timed
    try:
        for _ in range(5):
            spent[0] = 0.0
            t0 = time.perf_counter()
            for im in imgs:
                png_bytes(im)
            png.append(time.perf_counter() - t0)
            deflate.append(spent[0])
    finally:
        output.zlib.compress = real
    res[f"PNG files ({len(imgs)} per frame, png_bytes)"] = 1e3 * min(png)
    res["  of which zlib deflate (level 1)"] = 1e3 * min(deflate)
    for label, keys in PARTS.items():
        cum = 0.0
        for (file, line, name), (cc, nc, tt, ct, callers) in st.stats.items():
            for kf, kn in keys:
                if name == kn and (kf == "~" or file.endswith(kf)):
                    cum += ct
        res[label] = 1e3 * cum / frames
    return res


def ranks(np_: int = 2) -> dict:
    cfgpath, *sets = bunny_sets()
    cpu = {}
    with tempfile.TemporaryDirectory() as d:
        hook = Path(d) / "hook"
        hook.mkdir()
        (hook / "sitecustomize.py").write_text(_HOOK)
        for frames in (10, 30):
            dump = Path(d) / f"cpu{frames}"
            dump.mkdir()
            env = dict(os.environ, FRAME_CPU_DIR=str(dump),
                       PYTHONPATH=os.pathsep.join([str(hook), *filter(None, [os.environ.get("PYTHONPATH")])]))
            cmd = [sys.executable, "-m", "mannavisa.cli", "run", cfgpath, "--out", str(Path(d) / f"o{frames}"),
                   "--np", str(np_), "--frames", str(frames), *[a for s in sets for a in ("--set", s)]]
            p = subprocess.run(cmd, env=env, capture_output=True, text=True)
            if p.returncode:
                raise SystemExit(f"run failed: {p.stderr[-1000:]}")
            cpu[frames] = {int(f.stem[4:]): json.loads(f.read_text()) for f in dump.glob("rank*.json")}
    out = {}
    for r in sorted(cpu[30]):
        a, b = cpu[10][r], cpu[30][r]
        out[r] = 1e3 * ((b["user"] + b["system"]) - (a["user"] + a["system"])) / 20
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--only", choices=["parts", "ranks"])
    ap.add_argument("--frames", type=int, default=10, help="profiled frames (default 10)")
    args = ap.parse_args(argv)
    if args.only in (None, "parts"):
        res = parts(args.frames)
        print(f"by part, ms of CPU per frame (cProfile, {res['frames']} frames, one process; "
              f"profiled total {res['total_ms_per_frame']:.0f} ms/frame):")
        for label, v in res.items():
            if label not in ("frames", "total_ms_per_frame"):
                print(f"  {label:36s} {v:7.1f}")
    if args.only in (None, "ranks"):
        res = ranks()
        print("by rank, --np 2, ms of CPU per frame ((30-frame run - 10-frame run) / 20):")
        for r, v in res.items():
            print(f"  rank {r}: {v:.0f}")
        print(f"  total: {sum(res.values()):.0f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
