"""Every fixed-point width of the emulated hardware, in one place.

Notation sI.F: signed, I integer bits, F fraction bits (plus the sign);
uI.F: unsigned.  Values are held in Python/numpy int64, which is wider
than every register here, so the emulation never wraps by accident: where
the hardware register would overflow, setup saturates (and counts it).

Sources: VISA paper sec. 3.1 (parameter set), 3.2 (Algorithm 1), 3.3
(Algorithm 2, Figure 6: 16-bit shader data paths), 5 (24-bit z, 8-bit FCM).
"""
from __future__ import annotations

# --- screen space ---------------------------------------------------------
#: MANNA snaps window x/y to 1/256 pixel before setup (8 sub-pixel bits, as
#: rasterisers of the period did); setup arithmetic is then exact integer.
SUBPIXEL_BITS = 8
SUBPIXEL = 1 << SUBPIXEL_BITS

#: Edge x registers of the scanline initializer (SI): s15.16 in 32 bits.
#: 15 integer bits cover a 1280-pixel line with a wide margin; 16 fraction
#: bits keep the drift of n additions of a rounded slope below n * 2^-17 px
#: (< 0.008 px over 1024 scanlines).
X_FRAC_BITS = 16
X_ONE = 1 << X_FRAC_BITS
X_HALF = X_ONE >> 1
X_REG_BITS = 32

# --- depth ----------------------------------------------------------------
#: z-memory word: u24 (paper sec. 5).  The far plane maps to Z_FAR so the
#: conventional-z-buffer clear value Z_CLEAR = 2^24-1 stays behind every
#: fragment; this makes the Z-filter exactly equal to a LESS z-buffer.
Z_BITS = 24
Z_CLEAR = (1 << Z_BITS) - 1
Z_FAR = Z_CLEAR - 1
#: z, dz/dx, dz/dy in the parameter set: s24.7 in 32 bits.
Z_FRAC_BITS = 7
Z_REG_BITS = 32
#: SI/PCC z accumulators: 48 bits, so step 3's multiply round(x_l - x_ref) *
#: dz/dx (11-bit by 32-bit) never wraps.
Z_ACC_BITS = 48

# --- normals (RGB pipeline) ----------------------------------------------
#: Start normal, dN/dx, dN/dy: s1.30 in 32 bits per component.  Unit vertex
#: normals use the range (-2, 2); 30 fraction bits keep 2048 additions of a
#: rounded increment within 2^-19 of the exact plane.
N_FRAC_BITS = 30
N_REG_BITS = 32
#: The normal vector shader's data paths are 16 bits (Figure 6): the Z-
#: divider takes the top 16 bits of each accumulator, s1.14.
N_PATH_BITS = 16
N_PATH_SHIFT = N_FRAC_BITS - (N_PATH_BITS - 2)   # 30 -> 14 fraction bits
#: zn is clamped to at least 1 LSB of the 16-bit path before the divider:
#: zn -> 0 or zn < 0 (interpolated normals past a silhouette) then address
#: the rim cells of the map on the side of (xn, yn), never the far side.
ZN_MIN = 1

# --- Z-divider and arctan tables ------------------------------------------
#: The quotient xn/zn leaves the Z-divider as sign, 5-bit exponent and an
#: ATAN_BITS mantissa (default 10; [visa] atan_bits).  Exponents cover
#: 2^-16 .. 2^15 (the 16-bit operand range); smaller quotients read as 0.
Q_EXP_MIN = -16
Q_EXP_MAX = 15
ATAN_BITS_DEFAULT = 10

# --- reflectance map and colour -------------------------------------------
#: RM entries: lightness u0.12 (4096 levels) in a 16-bit word.
RM_BITS = 12
RM_ONE = (1 << RM_BITS) - 1
#: Hue in the parameter set: u16 of a full turn; saturation u8; both address
#: the HLS->RGB table together with the 12-bit lightness.
HUE_BITS = 16
SAT_BITS = 8
TRANSPARENCY_BITS = 8
#: Frame buffer pixel: 8 bits per R, G, B (32-bit word per pixel, Figure 10).
RGB_BITS = 8

# --- the comparison methods' registers (visa.shading modes 3, 4) ------------
#: Fast-Phong coefficient registers and forward-difference accumulators:
#: s3.28 in 32 bits on the link (all six orders), 64-bit accumulators with
#: the same 28 fraction bits, so forward differencing is exact.
FP_FRAC_BITS = 28
FP_REG_BITS = 32
#: Specular power table: 2^SPEC_BITS + 1 entries over t in [0, 1].
SPEC_BITS = 12
#: Polar angles theta/pi, phi/pi travel as s1.30 planes in the normal
#: fields; the shader's 16-bit path takes s1.14 of them (0.011 degrees).
POLAR_PATH_FRAC_BITS = N_FRAC_BITS - N_PATH_SHIFT

# --- dedicated setup processor's input (system.setup = dedicated) ---------------
#: Vertex record: x, y snapped to 1/2^SUBPIXEL_BITS px, with 14 integer
#: bits for 0 .. 8192 px, the largest display the config takes (a clipped
#: vertex may lie on the right edge, x = width): 22 bits, sent in 3 bytes
#: each (VREC_XY_BITS; the paper's 1280 px need 11 + 8); z u24.8 in 32 bits; the
#: shading values in the normal shader's 16-bit path width (N_PATH_BITS):
#: 3 normal components, 2 polar angles, or 1 (white) / 3 (coloured)
#: Gouraud lightnesses.  Triangle record: 3 indices into the node's vertex
#: table at the setup processor (1, 2 or 3 bytes: as many as the frame's
#: table needs) and a control byte.  Each run of one object's triangles in a batch carries an
#: attribute header (hue 16, saturation 8, transparency 8, ctrl 16, RM
#: index and spare 16 bits: 8 bytes); a batch header holds the counts (4).
VREC_XY_BITS = 14 + SUBPIXEL_BITS
VREC_XY_BYTES = -(-VREC_XY_BITS // 8)
VREC_Z_BYTES = 4
VREC_VALUE_BYTES = N_PATH_BITS // 8
TREC_CTRL_BYTES = 1
SETUP_ATTR_BYTES = 8
SETUP_BATCH_BYTES = 4

# --- depth compositing (system.decomposition = depth) -----------------------
#: A composited pixel crosses the link as its 24-bit colour (RGB_BITS x 3)
#: and its 24-bit z (Z_BITS); each run of written pixels of a scanline has
#: a 4-byte header (x 11, y 10, length 11 bits).
COMPOSE_PIXEL_BYTES = (3 * RGB_BITS + Z_BITS) // 8
COMPOSE_RUN_BYTES = 4

# --- Z-filter (sec. 5) -------------------------------------------------------
#: Frame counter memory: 8 bits per pixel; 2^8 - 1 = 255 segments, the most
#: that keep "FC differs from every FCM entry at the start of a frame".
FCM_BITS_DEFAULT = 8


def fcm_segments(fcm_bits: int) -> int:
    """Segments re-initialised one per frame: 2^bits - 1 (Figure 8: 2 bits, 3)."""
    return (1 << fcm_bits) - 1


def sat_range(bits: int) -> tuple[int, int]:
    """Signed range of a `bits`-wide two's-complement register."""
    return -(1 << (bits - 1)), (1 << (bits - 1)) - 1

# --- texture unit (sec. 7's texture and bump-mapping pipeline; visa.texture) -------
#: The parameter set's texture record carries three screen-space planes,
#: each a start value at the plane reference (the centre of pixel (xref, y0))
#: and x/y increments:
#:   q = (1/w) / max(1/w over the triangle's vertices): s1.30 in 32 bits, in
#:       (0, 1] at the vertices.  Normalising per triangle costs nothing
#:       (only the ratios s/q, t/q matter) and keeps q's 30 fraction bits
#:       significant: a triangle whose far vertex is 2^10 times farther than
#:       its near one still has 20 significant bits of q there.
#:   s = (u - u_off) q, t = (v - v_off) q: s7.24 in 32 bits.  u_off, v_off
#:       (i16, in the record) are floor(min u), floor(min v) of the triangle,
#:       so |s|, |t| < 128 whatever the mesh's coordinates: a triangle may
#:       span up to 127 repeats of its texture; 24 fraction bits give s to
#:       2^-24 of the texture, below 1/16 texel of the largest (4096-texel)
#:       texture after the divide by q >= 2^-8.
#: The planes are evaluated directly at each pixel, start + dy (row - y0) +
#: dx (x - xref), exact in the 64-bit accumulator (the 32-bit increments
#: times 13-bit offsets need 45 bits), so every pixel's value is a function
#: of the record alone, like the z and normal planes.
TEX_Q_FRAC_BITS = 30
TEX_ST_FRAC_BITS = 24
TEX_REG_BITS = 32
TEX_OFF_BITS = 16
#: u, v after the per-pixel divide: 16 fraction bits of the texture (a
#: 4096-texel texture keeps 4 sub-texel bits: the bilinear weights below).
#: The divide's dividend s << 22 stays within 54 bits.
TEX_UV_FRAC_BITS = 16
TEX_DIV_SHIFT = TEX_Q_FRAC_BITS + TEX_UV_FRAC_BITS - TEX_ST_FRAC_BITS
#: Bilinear weights: 8 bits (u8 of a texel, 0 .. 256 = 1.0); the 2x2 blend
#: of 8-bit texels by two 8-bit weights is exact in 24 bits, rounded to 8.
TEX_WEIGHT_BITS = 8
#: Texels per side of a texture (and of a height map): 1 .. 4096 (12 bits).
TEX_MAX_SIZE = 4096
#: Bump mapping: the height map's central differences (s9, in 1/255 of the
#: height unit) scale, by the texture's bump factor (s15.16, from
#: bump_scale and the RM size), to a whole number of RM cells added to each
#: of the two angle indices of the normal shader's RM address (the rm_size
#: cells per axis span the angle range; visa.normal_shader).
BUMP_K_FRAC_BITS = 16
