"""Frame buffer: eight interleaved banks A..H, double buffered (sec. 6,
Figures 9, 10).

Bank of pixel (x, y): even lines cycle A B C D E F G H, odd lines
E F G H A B C D, so vertically adjacent pixels are four banks apart and a
short span's next-line start rarely hits a bank still busy.  Each bank
needs 8 x 25 ns per access; writes are issued 25 ns apart (the access
time displacement): 40 M pixels/s while consecutive writes hit free
banks; a write to a busy bank stalls until it frees (the timing model in
visa.fast.framebuffer counts those stall cycles).  Each bank has an upper and a
lower half: the renderer draws into one while video reads the other.
"""
from __future__ import annotations

import numpy as np

BANKS = 8
BANK_NAMES = "ABCDEFGH"
SEQUENCES = {"even-odd": 0, "plain": 1}


def bank_of(x, y, sequence: str = "even-odd"):
    """Bank index (0 = A) of pixel (x, y); vectorises over arrays."""
    x = np.asarray(x)
    y = np.asarray(y)
    if sequence == "plain":
        return x % BANKS
    return (x + 4 * (y & 1)) % BANKS


def line_sequence(y: int, n: int, sequence: str = "even-odd") -> str:
    """Bank letters of the first n pixels of line y (Figure 10b)."""
    return "".join(BANK_NAMES[int(b)] for b in bank_of(np.arange(n), y, sequence))


class FrameBuffer:
    """Two halves of RGB888, selected per write by the parameter set's
    frame-buffer control bit; swap() flips which half video shows."""

    def __init__(self, width: int, height: int, background=(0, 0, 0)):
        self.width, self.height = width, height
        self.background = np.asarray(background, np.uint8)
        self.color = np.empty((2, height * width, 3), np.uint8)
        # one plain byte fill when R = G = B (a broadcast of the 3-vector
        # over 1.3 M pixels costs 6 ms a frame, the fill 0.3 ms)
        self._grey = bool((self.background == self.background[0]).all())
        self._bg_row = np.tile(self.background, (width, 1))
        self.front = 0
        for h in (0, 1):
            self._fill(h)

    @property
    def back(self) -> int:
        return 1 - self.front

    def clear_back(self):
        """Background fill of the drawing half, done by the TMS34020 as a
        2-D operation while the previous frame is shown (not charged to
        the rendering processor)."""
        self._fill(self.back)

    def _fill(self, h: int):
        half = self.color[h]
        if self._grey:
            half.fill(self.background[0])
        else:
            half.reshape(self.height, self.width, 3)[:] = self._bg_row

    def swap(self):
        self.front = self.back

    def image(self, half: int | None = None) -> np.ndarray:
        h = self.front if half is None else half
        return self.color[h].reshape(self.height, self.width, 3)
