"""The HLS->RGB conversion table (visa/hls.py, paper sec. 3.3) against
Python's colorsys, an independent implementation of the same Foley & van
Dam HLS model: every 12-bit lightness of a row, 0 = black and
RM_ONE = 4095 = full scale, for grey, pure and pale colours."""
from __future__ import annotations

import colorsys

import numpy as np
import pytest

from visa import fixedpoint as fx
from visa.hls import table_row


@pytest.mark.parametrize("hue_deg, sat", [(0.0, 0.0), (0.0, 1.0), (30.0, 0.8), (200.0, 0.6), (300.0, 0.25)])
def test_table_row_is_colorsys(hue_deg, sat):
    hue16 = int(round(hue_deg / 360.0 * 65536)) & 0xFFFF
    sat8 = int(round(sat * 255))
    row = table_row(hue16, sat8).astype(np.int64)
    h, s = hue16 / 65536.0, sat8 / 255.0
    want = np.array([colorsys.hls_to_rgb(h, lv / fx.RM_ONE, s) for lv in range(fx.RM_ONE + 1)]) * 255.0
    # exact halves (a rounding tie either way) are the only latitude
    tie = np.abs(want - np.floor(want) - 0.5) < 1e-9
    diff = np.abs(row - np.rint(want))
    assert ((diff == 0) | (tie & (diff <= 1))).all(), np.argwhere(diff > 0)[:5]
    assert row[0].tolist() == [0, 0, 0] and row[fx.RM_ONE].tolist() == [255, 255, 255]
