"""The executor's image writer: PNGs encoded and written in a background
thread (zlib releases the GIL), so the frames go on while they are
written; a write's error surfaces at the next write or at drain()."""
from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np

from ..output import write_png


#: images queued for the PNG writer at most (two stereo frames): a writer
#: slower than the frames (a loaded machine) holds the frames back rather
#: than queue images and their Futures without bound
MAX_PENDING_WRITES = 6


class ImageWriter:
    def __init__(self):
        self._pool = None           # started on first use
        self._pending = []

    def write(self, path: Path, img: np.ndarray):
        if self._pool is None:
            self._pool = ThreadPoolExecutor(max_workers=1, thread_name_prefix="png")
        # keep only unfinished writes (a long run would otherwise hold every
        # frame's Future); a finished write's error surfaces here
        still = []
        for fut in self._pending:
            if not fut.done():
                still.append(fut)
            elif fut.exception() is not None:
                self._pending = still
                raise fut.exception()
        while len(still) >= MAX_PENDING_WRITES:
            if still[0].exception() is not None:     # waits for the oldest write
                self._pending = still
                raise still[0].exception()
            still.pop(0)
        self._pending = still
        self._pending.append(self._pool.submit(write_png, path, img))

    def drain(self, raise_errors: bool):
        """Wait for every write handed over; raise the first error if asked."""
        err = None
        for fut in self._pending:
            try:
                fut.result()
            except BaseException as e:      # noqa: BLE001 - re-raised below
                err = err or e
        self._pending = []
        if err is not None and raise_errors:
            raise err
