"""The study's own assumptions: what the paper's figures were measured on,
which the paper does not say, registered like the model constants
(provenance, range, prior, source) so that ``study constants`` lists them
and ``study sensitivity`` / ``study validate`` sweep them.

Each is not a config key but a mapping onto config keys (``sets``): the
polygon shape of the test scene onto ``scene.transform``, the node count
of the 520 K machine onto ``system.manna_nodes``, the display behind the
0.1 ms FCM figure onto ``visa.t_pixel`` (derived from it), and the frame
time "real time" means, which enters the reflectance-map figure only.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

from visa.zfilter import ZFilter

from ..config import Prov

#: the paper's Z-filter figure the display's t_pixel is derived from (sec. 5)
FCM_INIT_S = 0.1e-3
#: the clock steps t_pixel is rounded to: 0.1 ms / 5,140 = 19.5 ns -> 50 MHz
CLOCK_STEP_HZ = 5e6

#: displays of the time, by pixel count (the levels of study.fcm_display)
DISPLAYS = {1024 * 768: "1024x768", 1152 * 900: "1152x900", 1280 * 1024: "1280x1024", 1600 * 1200: "1600x1200"}
_DISPLAY_WH = {1024 * 768: (1024, 768), 1152 * 900: (1152, 900), 1280 * 1024: (1280, 1024),
               1600 * 1200: (1600, 1200)}


def fcm_entries(pixels: int, fcm_bits: int = 8) -> int:
    """Entries of the FCM segment one frame initialises on a display of
    `pixels` (the Z-filter model's own segmentation, visa.zfilter)."""
    w, h = _DISPLAY_WH.get(int(pixels), (int(pixels), 1))
    return ZFilter(w, h, fcm_bits).segment_size(0)


def t_pixel_for(pixels: int) -> float:
    """visa.t_pixel derived from the 0.1 ms on that display: one FCM entry
    per clock, the clock rounded to a 5 MHz step (1280x1024: 19.46 ns ->
    50 MHz -> 20 ns, the default)."""
    f = fcm_entries(pixels) / FCM_INIT_S
    return 1.0 / (round(f / CLOCK_STEP_HZ) * CLOCK_STEP_HZ)


def aspect_transform(a: float) -> str:
    """scene.transform stretching the scene a in x and 1/a in y: the
    polygons keep their area (15 px) and change their height."""
    return f"scene.transform=[[{a!r},0,0,0],[0,{1.0 / a!r},0,0],[0,0,1,0],[0,0,0,1]]"


@dataclass(frozen=True)
class Assumption:
    key: str
    value: float
    integer: bool
    prov: Prov
    sets: Callable[[float], list[str]]     # value -> --set texts
    applies: Callable[[dict], bool]        # does a config's measurement depend on it?
    why_applies: str = ""


def _builtin_scene(cfg: dict) -> bool:
    return cfg["scene"].get("transform") is None and not cfg["scene"].get("objects")


ASPECTS = tuple(2.0 ** (k / 4) for k in range(-4, 5))

ASSUMPTIONS: dict[str, Assumption] = {a.key: a for a in (
    Assumption("study.polygon_aspect", 1.0, False, Prov(
        "assumed", "sec. 2 gives the test polygons' size (15 pixels), not their shape.  The built-in "
        "sphere's 15-px triangles span 6.38 scanlines each; stretching the test scene a in x and 1/a "
        "in y keeps their area and changes their height (a = 2: 2.9 scanlines, a = 1/2: 13.6), and "
        "the SI works per scanline (sec. 3.2).  1: the sphere as built", "x",
        "test set-up", lo=ASPECTS[0], hi=ASPECTS[-1], prior="levels",
        levels=tuple((a, 1) for a in ASPECTS),
        prior_why="log-uniform over 1/2..2 in nine steps of 2^(1/4), equally weighted (a wide and a "
                  "tall polygon as likely; nine scenes, each set up once per worker)"),
        sets=lambda v: [] if v == 1.0 else [aspect_transform(v)], applies=_builtin_scene,
        why_applies="a built-in scene without its own transform"),
    Assumption("study.paper_nodes", 8, True, Prov(
        "assumed", "sec. 2 gives 520 K polygons/s 'in combination with the MANNA computer', not the "
        "nodes that computed them; 8 nodes on one crossbar (configs/mono.toml) leave the link the "
        "limit, as the paper says (4 nodes: MANNA-bound at 445 K); lo 4; one 16x16 crossbar "
        "with the VISA: hi 15)", "nodes", "test set-up", lo=4, hi=15, prior="uniform",
        prior_why="each node count 4..15 equally weighted: a machine of one crossbar"),
        sets=lambda v: [f"system.manna_nodes={int(v)}"],
        applies=lambda cfg: cfg["system"]["topology"] != "clustered",
        why_applies="a machine of one crossbar (not system.topology = clustered)"),
    Assumption("study.fcm_display", 1280 * 1024, True, Prov(
        "assumed", "sec. 5's 0.1 ms FCM init is for a display the paper does not state; visa.t_pixel "
        "is derived from it (one entry per clock, rounded to 5 MHz).  1280x1024: the 135 MHz video "
        "multiplex of sec. 6 is the pixel clock of 1280x1024 at 75 Hz, and 16 MB of image storage in "
        "two halves hold 2 M 32-bit pixels (1600x1200 at most)", "pixels", "test set-up",
        lo=1024 * 768, hi=1600 * 1200, prior="levels",
        levels=((1024 * 768, 1), (1152 * 900, 1), (1280 * 1024, 2), (1600 * 1200, 1)),
        prior_why="the displays of the time the image memory holds; 1280x1024 weighs double (the "
                  "135 MHz video clock)", shown="1280x1024 (t_pixel 20 ns)"),
        sets=lambda v: [f"visa.t_pixel={t_pixel_for(int(v))!r}"], applies=lambda cfg: True),
    Assumption("study.frame_time", 0.04, False, Prov(
        "assumed", "sec. 4: 'a MANNA node is responsible for the real-time RM-update'; the paper "
        "gives no frame rate.  40 ms: 25 frames/s (video rate); lo 33 ms (30 Hz), hi 100 ms (10 "
        "Hz, the least that still reads as motion)", "s", "test set-up", lo=1 / 30, hi=0.1,
        prior="log-triangular", mode=0.04, prior_why="peaks at video rate, symmetric in ratio"),
        sets=lambda v: [], applies=lambda cfg: True),
)}


def rows() -> list[dict]:
    """The assumptions as model_constants() rows (study constants)."""
    out = []
    for a in ASSUMPTIONS.values():
        pv = a.prov
        out.append({"key": a.key, "value": a.value, "shown": pv.shown, "unit": pv.unit,
                    "provenance": pv.kind, "source": pv.source, "group": pv.group, "config_key": False,
                    "timing": True, "applies": [], "lo": pv.lo, "hi": pv.hi, "prior": pv.prior,
                    "mode": pv.mode, "levels": [list(x) for x in pv.levels], "prior_why": pv.prior_why,
                    "study": True})
    return out
