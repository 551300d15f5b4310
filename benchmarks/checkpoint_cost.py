"""What a checkpoint costs: bytes on disk and time, against one frame.

Runs configs/stereo.toml (1280x1024 stereo, 14 MANNA nodes) in this
process (mannavisa.system.run with the in-process transport), frame by
frame, and after each frame past the first writes a checkpoint as
`mannavisa run --checkpoint-every` does (every image of the frame on disk
first, the roles' snapshots gathered, the file written and fsynced,
older ones pruned); then reads the newest back and restores it into a
fresh run.  Prints the median frame wall time (without checkpoint), the
checkpoint's size and write time, and the read + restore time:

    python benchmarks/checkpoint_cost.py                   # 6 frames, 1280x1024 stereo
    python benchmarks/checkpoint_cost.py --frames 4 --set display.width=640 --json
"""
from __future__ import annotations

import argparse
import json
import statistics
import sys
import tempfile
import time
from pathlib import Path

from mannavisa.config import load_config
from mannavisa.system import checkpoint as ck
from mannavisa.system.run import Run
from network.host.transport import InprocTransport

ROOT = Path(__file__).resolve().parents[1]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("config", nargs="?", default=str(ROOT / "configs" / "stereo.toml"))
    ap.add_argument("--frames", type=int, default=6)
    ap.add_argument("--set", dest="overrides", action="append", default=[], metavar="SECTION.KEY=VALUE",
                    help="e.g. scene.spin_deg_per_frame=7 (default: the config as it is)")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args(argv)
    ov = ["scene.spin_deg_per_frame=7", "system.rm_every_frame=true", *args.overrides]
    cfg = load_config(args.config, ov)
    with tempfile.TemporaryDirectory(prefix="ckpt-cost-") as d:
        out = Path(d)
        rec = ck.make_record(cfg, args.frames + 1, 1, args.config, ov)
        cp = ck.Checkpointer(out, rec)
        r = Run(cfg, InprocTransport())
        r.frames_total = args.frames + 1
        cp.start(r)
        frame_s, write_s = [], []
        for f in range(args.frames):
            t0 = time.perf_counter()
            r.frame(f, out)
            r.flush()               # the frame's images on disk: a frame's whole wall time
            t1 = time.perf_counter()
            if f > 0:               # frame 0 includes numba's cache load
                frame_s.append(t1 - t0)
            cp.after_frame(r, f)
            write_s.append(time.perf_counter() - t1)
        path = ck.listing(out / ck.DIR_NAME)[-1][1]
        size = path.stat().st_size
        t0 = time.perf_counter()
        _, body = ck.resume_point(out)
        fresh = Run(body["record"]["config"], InprocTransport())
        ck.restore(fresh, body, path)
        read_s = time.perf_counter() - t0
    d = cfg["display"]
    res = {"display": f"{d['width']}x{d['height']}", "output": cfg["system"]["output"],
           "frames": args.frames, "frame_wall_s_median": statistics.median(frame_s),
           "checkpoint_bytes": size, "checkpoint_write_s_median": statistics.median(write_s[1:] or write_s),
           "checkpoint_write_s": write_s, "read_restore_s": read_s, "frame_wall_s": frame_s}
    if args.json:
        print(json.dumps(res, indent=2))
    else:
        print(f"{res['display']} {res['output']}: frame {res['frame_wall_s_median'] * 1e3:.0f} ms wall (median of "
              f"{len(frame_s)}); checkpoint {size / 1e6:.2f} MB, written in "
              f"{res['checkpoint_write_s_median'] * 1e3:.0f} ms (median), read + restored in {read_s * 1e3:.0f} ms")
    return 0


if __name__ == "__main__":
    sys.exit(main())
