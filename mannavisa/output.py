"""Atomic output: write to a temporary file in the target directory, then
rename, so a reader never sees a half-written PNG or JSON."""
from __future__ import annotations

import csv
import io
import json
import os
import struct
import tempfile
import threading
import zlib
from pathlib import Path

import numpy as np
from PIL import Image


# Temporary files of writes in progress. A process that must end at once
# (its launcher was SIGKILLed) calls abandon_writes(): under the lock no new
# temporary file starts and no rename happens, so each file is either whole
# in place or gone.
_LOCK = threading.Lock()
_INFLIGHT: set[str] = set()


def abandon_writes() -> None:
    """Remove the temporary file of every write in progress and block all
    further writes of this process; the caller then ends the process."""
    _LOCK.acquire()          # never released: the process is about to end
    for tmp in list(_INFLIGHT):
        try:
            os.unlink(tmp)
        except OSError:
            pass
    _INFLIGHT.clear()


def atomic_write(path: Path, write):
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with _LOCK:
        fd, tmp = tempfile.mkstemp(prefix="." + path.name + ".", suffix=".tmp", dir=path.parent)
        _INFLIGHT.add(tmp)
    try:
        with os.fdopen(fd, "wb") as f:
            write(f)
            f.flush()
            os.fsync(f.fileno())
        # mkstemp creates 0600; give the file the usual mode for the umask
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)
        with _LOCK:
            os.replace(tmp, path)
            _INFLIGHT.discard(tmp)
    except BaseException:
        with _LOCK:
            try:
                os.unlink(tmp)
            except OSError:
                pass
            _INFLIGHT.discard(tmp)
        raise


def png_bytes(img: np.ndarray) -> bytes:
    """RGB8 PNG of img: every row 'up'-filtered, deflate level 1. Pillow's
    adaptive filter choice takes twice as long (33 ms against 17 ms for a
    1280 x 1024 frame), and zlib releases the GIL, so a background writer
    overlaps the next frame."""
    h, w, _ = img.shape
    x = np.ascontiguousarray(img, np.uint8).reshape(h, w * 3)
    raw = np.empty((h, 1 + w * 3), np.uint8)
    raw[:, 0] = 2
    raw[0, 1:] = x[0]
    np.subtract(x[1:], x[:-1], out=raw[1:, 1:])
    ihdr = struct.pack(">IIBBBBB", w, h, 8, 2, 0, 0, 0)
    return b"".join((b"\x89PNG\r\n\x1a\n", _chunk(b"IHDR", ihdr),
                     _chunk(b"IDAT", zlib.compress(raw, 1)), _chunk(b"IEND", b"")))


def _chunk(tag: bytes, data: bytes) -> bytes:
    return struct.pack(">I", len(data)) + tag + data + struct.pack(">I", zlib.crc32(data, zlib.crc32(tag)))


def write_png(path, image: np.ndarray):
    data = png_bytes(image)
    atomic_write(path, lambda f: f.write(data))


def write_json(path, obj):
    data = json.dumps(obj, indent=2, sort_keys=False).encode() + b"\n"
    atomic_write(path, lambda f: f.write(data))


def write_text(path, text: str):
    atomic_write(path, lambda f: f.write(text.encode()))


#: frame time of an animated PNG (--animate): 25 frames per second
ANIMATION_FRAME_MS = 40


def write_apng(path, images, frame_ms: int = ANIMATION_FRAME_MS):
    """One animated PNG (APNG, Pillow) of the images, looping."""
    ims = [Image.fromarray(np.ascontiguousarray(a, np.uint8), "RGB") for a in images]
    if not ims:
        raise ValueError("an animation needs at least one image")
    buf = io.BytesIO()
    ims[0].save(buf, format="PNG", save_all=True, append_images=ims[1:], duration=frame_ms, loop=0,
                compress_level=1)
    data = buf.getvalue()
    atomic_write(path, lambda f: f.write(data))


def _exact(v):
    return repr(v) if isinstance(v, float) else v


def write_csv(path, cols, rows: list[dict], cell=_exact, lineterminator: str = "\r\n"):
    """rows (dicts) under the columns cols, written atomically; each cell
    through cell() (default: a float as its repr, exact), a missing cell
    empty."""
    buf = io.StringIO(newline="")
    w = csv.DictWriter(buf, fieldnames=list(cols), extrasaction="ignore", lineterminator=lineterminator)
    w.writeheader()
    for r in rows:
        w.writerow({c: cell(r[c]) if c in r else "" for c in cols})
    write_text(path, buf.getvalue())
