"""Z-filter with frame counter memory, paper sec. 5, Figure 8.

24-bit z-memory, 8-bit frame counter memory (FCM, one entry per pixel) and
a frame counter (FC).  Start: FCM = 0, FC = 1.  A pixel whose FCM != FC
holds a stale z: it is written directly, no z comparison.  FCM == FC needs
the real comparison (LESS).  Every z write stores FC in the FCM.  After a
frame one segment of the FCM (there are 2^bits - 1, visited in turn) is
set to FC, then FC += 1 mod 2^bits.  An entry is then at most 2^bits - 2
frames old, so FC differs from every FCM entry at the start of each frame.
"""
from __future__ import annotations

import numpy as np

from . import fixedpoint as fx
from .state import as_int, copy_into


class ZFilter:
    def __init__(self, width: int, height: int, fcm_bits: int = fx.FCM_BITS_DEFAULT):
        self.width, self.height = width, height
        self.bits = fcm_bits
        self.segments = fx.fcm_segments(fcm_bits)
        npix = width * height
        self.zmem = np.full(npix, fx.Z_CLEAR, np.uint32)   # u24 in 32-bit words
        self.fcm = np.zeros(npix, np.uint16 if fcm_bits > 8 else np.uint8)
        self.fc = 1
        self.next_segment = 0
        # segment k = pixels [bounds[k], bounds[k+1]): contiguous addresses
        self.bounds = (np.arange(self.segments + 1, dtype=np.int64) * npix) // self.segments
        self.comparisons = 0
        self.skipped = 0

    def test_and_write(self, p: int, z: int) -> bool:
        """Scalar reference: True if the pixel is visible (and written)."""
        if self.fcm[p] != self.fc:
            self.skipped += 1
            self.zmem[p] = z
            self.fcm[p] = self.fc
            return True
        self.comparisons += 1
        if z < self.zmem[p]:
            self.zmem[p] = z
            return True
        return False

    def segment_size(self, k: int) -> int:
        return int(self.bounds[k + 1] - self.bounds[k])

    def end_frame(self) -> int:
        """Re-initialise the next FCM segment, advance FC; returns entries
        written (the initialization cost)."""
        k = self.next_segment
        a, b = self.bounds[k], self.bounds[k + 1]
        self.fcm[a:b] = self.fc
        self.next_segment = (k + 1) % self.segments
        self.fc = (self.fc + 1) & ((1 << self.bits) - 1)
        return int(b - a)

    # -- checkpoints (mannavisa/system/checkpoint.py) ---------------------
    def snapshot(self) -> dict:
        """z memory, FCM, FC and the next segment to initialise: all the
        Z-filter carries from one frame into the next."""
        return {"zmem": self.zmem, "fcm": self.fcm, "fc": int(self.fc),
                "next_segment": int(self.next_segment),
                "comparisons": int(self.comparisons), "skipped": int(self.skipped)}

    def restore(self, s: dict) -> None:
        copy_into(self.zmem, s["zmem"], "z memory")
        copy_into(self.fcm, s["fcm"], "frame counter memory")
        self.fc = as_int(s["fc"], "frame counter") & ((1 << self.bits) - 1)
        self.next_segment = as_int(s["next_segment"], "FCM segment") % self.segments
        self.comparisons = as_int(s["comparisons"], "z comparisons")
        self.skipped = as_int(s["skipped"], "z writes without comparison")
