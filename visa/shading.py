"""The shading methods, defined once.

Every reader takes the methods from ``METHODS``: config validation
(``visa.shading``), MANNA's setup (what the RGB pipeline interpolates,
how its planes are set up, what the parameter set carries besides), the
VISA kernel's dispatch (``mode``: the parameter set's ctrl bits 0-2, one
kernel branch per mode), the accuracy study's cost model and the docs.
Adding a method is one entry here plus its code: a kernel branch for a new
mode, and what MANNA computes for it (manna.pipeline dispatches on the
fields below).

Hardware modes (ctrl bits 0-2, sec. 3.1 "shading mode"): the paper's VISA
has the reflectance-map Phong (0) and Gouraud (1).  Modes 2-4 are the
emulator's comparison methods: the float64 Phong reference (2, not
hardware), fast Phong (3, Bishop & Weimer 1986) and polar-angle
interpolation (4, Clausen 1989).  Modes 5-7 are refused by the renderer.
"""
from __future__ import annotations

from dataclasses import dataclass, field

# ctrl bits 0-2: the kernel branch that renders each mode
MODE_RM = 0
MODE_GOURAUD = 1
MODE_PHONG = 2
MODE_FAST_PHONG = 3
MODE_POLAR = 4
#: modes whose parameter sets carry an extension record (visa.extension)
EXTENDED_MODES = (MODE_FAST_PHONG, MODE_POLAR)


@dataclass(frozen=True)
class ShadingMethod:
    """One value of ``visa.shading``.

    interpolates: what the RGB pipeline's three s1.30 planes carry:
        "normal" (eye-space normal), "lightness" (Gouraud R, G, B computed
        per vertex by MANNA) or "polar-angles" (theta/pi, phi/pi, 0).
    planes: how setup fits those planes: "direction" (only the direction
        matters, so an overflowing plane is scaled by a power of two) or
        "absolute" (values as they are; an overflowing sliver is shaded
        flat, counted in gouraud_flat).
    extension: the extension record MANNA appends to each parameter set
        (visa.extension), or None.
    side_data: a float64 side record per triangle for the reference
        shader (not hardware, not charged on the link).
    subdivide: MANNA subdivides the mesh for the view first (dirty Phong).
    uses_rm: the kernel branch reads the reflectance maps.
    cost: the modeled operations that differ between methods (keys in
        mannavisa.studies.accuracy), with their explanation in cost_text
        (per pixel, per vertex / polygon).
    """
    name: str
    mode: int
    interpolates: str
    planes: str
    doc: str
    cost: dict = field(default_factory=dict)
    cost_text: tuple = ("", "")
    extension: str | None = None
    side_data: bool = False
    subdivide: bool = False
    uses_rm: bool = False


_ALL = (
    ShadingMethod(
        "reflectance-map", MODE_RM, "normal", "direction",
        "Phong through the reflectance map addressed by the normal's two angles (the paper's VISA)",
        cost=dict(pixel=8, scanline=9, rm_entry_light=21),
        cost_text=("3 adds + 2 divides + 2 arctan table lookups + 1 RM access",
                   "none per vertex; 21 per RM entry and light when the map is recomputed"),
        uses_rm=True),
    ShadingMethod(
        "phong", MODE_PHONG, "normal", "direction",
        "exact per-pixel Phong in float64, the reference (not hardware)",
        cost=dict(pixel=13, pixel_light=21, pixel_local=13, scanline=9),
        cost_text=("3 adds (normal) + normalise (3 mul, 2 add, sqrt, reciprocal, 3 mul = 10) "
                   "+ per light N.L 5, R 7, R.V 5, power 1, kd/ks/sum 3 = 21; local viewer "
                   "+13 (interpolate and normalise V); ~10x Gouraud",
                   "none beyond the common transform"),
        side_data=True),
    ShadingMethod(
        "gouraud", MODE_GOURAUD, "lightness", "absolute",
        "Gouraud: the lighting model at the vertices, lightness interpolated (the paper's VISA)",
        cost=dict(pixel=3, scanline=9, vertex=10, vertex_light=21, vertex_local=10),
        cost_text=("3 adds (R, G, B lightness)", "per vertex: normalise (10) + Phong model "
                   "(21 per light; local viewer +10)")),
    ShadingMethod(
        "dirty-phong", MODE_GOURAUD, "lightness", "absolute",
        "Gouraud on the mesh subdivided for the view to visa.dirty_phong_pixels",
        cost=dict(pixel=3, scanline=9, vertex=10, vertex_light=21, vertex_local=10, new_vertex=19,
                  face_out=11),
        cost_text=("3 adds (Gouraud)", "Gouraud's per-vertex lighting on the subdivided mesh; "
                   "per new vertex 19 (midpoint, renormalised normal), per face 11 (edge tests)"),
        subdivide=True),
    ShadingMethod(
        "fast-phong", MODE_FAST_PHONG, "normal", "direction",
        "fast Phong: second-order Taylor series per triangle and light (Bishop & Weimer 1986)",
        cost=dict(pixel_light=6, scanline_light=20, polygon_light=1500),
        cost_text=("per light 5 adds + 1 specular-table access (Bishop & Weimer)",
                   "Taylor series: ~500 flops per polygon vertex and light ([APG88], as the paper "
                   "quotes), 3 vertices per parameter set"),
        extension="fast-phong"),
    ShadingMethod(
        "polar-angle", MODE_POLAR, "polar-angles", "absolute",
        "the normal's polar angles interpolated, the lighting model per pixel (Clausen 1989)",
        cost=dict(pixel=8, pixel_light=21, scanline=6, vertex=13, polygon=4),
        cost_text=("2 adds (theta, phi) + 4 sin/cos table lookups + 2 mul (rebuild n) "
                   "+ the Phong model without normalisation (21 per light)",
                   "per vertex normalise + arccos + atan2 (13); per polygon phi unwrap (4)"),
        extension="polar-angle"),
)

#: name -> method, in the order config validation and the docs list them
METHODS: dict[str, ShadingMethod] = {m.name: m for m in _ALL}
NAMES = tuple(METHODS)


def method(name: str) -> ShadingMethod:
    return METHODS[name]
