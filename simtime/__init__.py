"""Virtual time, the one home of its unit: integer ticks of 1 ps.

Every model keeps its clock in ticks (int, or int64 arrays), so ties are
exact and results do not depend on float rounding; seconds appear only
where a figure is reported (stats.json's ``*_s``) or a config gives a
duration.  This package sits below every layer (visa, network, manna and
the application import it; it imports nothing of the project).  The
conversions are written once here, with the same arithmetic everywhere:

    seconds -> ticks   round(s * TICKS_PER_S)            to_ticks, to_ticks_array
    ticks -> seconds   t * S_PER_TICK                     to_seconds
"""
from __future__ import annotations

import numpy as np

#: ticks per second (1 tick = 1 ps: the VISA's 25 ns pixel clock and the
#: 50 MB/s link's 20 ns per byte are whole numbers of ticks)
TICKS_PER_S = 10 ** 12
#: seconds per tick
S_PER_TICK = 1e-12
TICKS_PER_US = 10 ** 6
#: the latest virtual time any model may reach: 2^62 ticks (about 53 days),
#: leaving int64 headroom for sums of two times
HORIZON_TICKS = 2 ** 62


def to_ticks(seconds: float) -> int:
    """A duration or time in seconds as the nearest whole tick."""
    return int(round(seconds * TICKS_PER_S))


def to_ticks_array(seconds) -> np.ndarray:
    """to_ticks of every element (float64 seconds -> int64 ticks)."""
    return np.rint(np.asarray(seconds, np.float64) * TICKS_PER_S).astype(np.int64)


def to_seconds(ticks):
    """Ticks (int or array) as seconds, for reporting."""
    return ticks * S_PER_TICK
