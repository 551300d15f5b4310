"""OpenGL reference renderer (moderngl, EGL, offscreen) for the emulator.

A conformant OpenGL 3.3 core rendering of the same scene the emulator
draws: the emulator's own mesh, model, view and projection matrices, back
faces culled (CCW front), depth test LESS on a 24-bit depth buffer, RGBA8
colour, no MSAA, pixel centres at half integers (OpenGL's rules).  The
fragment shader implements the emulator's lighting convention per pixel
(manna/reflectance.py) with perspective-correct eye-space position and
normal, followed by Foley & van Dam's HLS -> RGB (visa/hls.py):

    L_c = ka + sum_lights color_c * (kd max(N.L, 0) + ks max(R.V, 0)^n)
    (specular only where N.L > 0; R = 2 (N.L) N - L; clamped to [0, 1])
    rgb_c = component c of HLS->RGB(hue, L_c, saturation)

V is the unit vector from the surface point to the eye, or (0, 0, 1) in
eye space when ``visa.local_viewer = false``.  Alpha is 1 where a fragment
was written and 0 elsewhere: that is the coverage mask.

    rgb, mask = render_gl(cfg, frame=0)       # (H, W, 3) uint8, (H, W) bool
    stats = time_gl(cfg, repeats=10)          # median ms: draw+finish, readback
    compare(img_a, mask_a, img_b, mask_b)     # coverage agreement, masked PSNR

Needs the optional ``moderngl`` package (``pip install moderngl``) and an
EGL driver (Mesa llvmpipe works); ``gl_available()`` tells.
"""
from __future__ import annotations

import math
import statistics
import time

import numpy as np

__all__ = ["gl_available", "GLReference", "render_mesh", "render_gl", "time_gl",
           "scene_inputs", "unit_transform", "compare", "coverage_agreement", "masked_psnr"]

MAX_LIGHTS = 8  # mannavisa.config: scene.lights holds at most 8

VERTEX_SHADER = """
#version 330 core
uniform mat4 u_mv;      // model-view
uniform mat4 u_proj;
uniform mat3 u_nmat;    // inverse transpose of the model-view's 3x3
in vec3 in_pos;
in vec3 in_nrm;
out vec3 v_eye;         // eye-space position (perspective-correct varying)
out vec3 v_nrm;         // eye-space normal, not normalised
void main() {
    vec4 e = u_mv * vec4(in_pos, 1.0);
    v_eye = e.xyz;
    v_nrm = u_nmat * in_nrm;
    gl_Position = u_proj * e;
}
"""

FRAGMENT_SHADER = """
#version 330 core
#define MAX_LIGHTS %d
uniform int u_nlights;
uniform vec3 u_ldir[MAX_LIGHTS];   // unit, eye space, towards the light
uniform vec3 u_lcol[MAX_LIGHTS];
uniform vec4 u_mat;                // ka, kd, ks, shininess
uniform bool u_local_viewer;
uniform float u_hue;               // degrees
uniform float u_sat;
in vec3 v_eye;
in vec3 v_nrm;
out vec4 f_color;

float hls_value(float n1, float n2, float h) {
    h = mod(h, 360.0);
    if (h < 60.0) return n1 + (n2 - n1) * h / 60.0;
    if (h < 180.0) return n2;
    if (h < 240.0) return n1 + (n2 - n1) * (240.0 - h) / 60.0;
    return n1;
}

float hls_channel(float l, float h) {   // one RGB component of HLS(h, l, u_sat)
    if (u_sat == 0.0) return l;
    float m2 = (l <= 0.5) ? l * (1.0 + u_sat) : l + u_sat - l * u_sat;
    float m1 = 2.0 * l - m2;
    return clamp(hls_value(m1, m2, h), 0.0, 1.0);
}

void main() {
    vec3 n = v_nrm;
    float len = length(n);
    if (len > 0.0) n /= len;
    vec3 v = u_local_viewer ? normalize(-v_eye) : vec3(0.0, 0.0, 1.0);
    float ka = u_mat.x, kd = u_mat.y, ks = u_mat.z, shin = u_mat.w;
    vec3 lum = vec3(ka);
    for (int k = 0; k < u_nlights; ++k) {
        vec3 l = u_ldir[k];
        float nl = dot(n, l);
        if (nl > 0.0) {
            vec3 r = 2.0 * nl * n - l;
            float rv = dot(r, v);
            // max(R.V, 0)^shininess, with 0^0 = 1
            float spec = (rv > 0.0) ? pow(rv, shin) : ((shin == 0.0) ? 1.0 : 0.0);
            lum += (kd * nl + ks * spec) * u_lcol[k];
        }
    }
    lum = clamp(lum, 0.0, 1.0);
    f_color = vec4(hls_channel(lum.r, u_hue + 120.0),
                   hls_channel(lum.g, u_hue),
                   hls_channel(lum.b, u_hue - 120.0), 1.0);
}
""" % MAX_LIGHTS

# the textured program (a scene with scene.texture, visa.texture): the
# texture coordinates as a perspective-correct varying, the texel's RGB
# multiplying the shaded RGB (GL's modulate), no mipmaps
TEX_VERTEX_SHADER = VERTEX_SHADER.replace("in vec3 in_nrm;", "in vec3 in_nrm;\nin vec2 in_uv;\nout vec2 v_uv;") \
    .replace("v_nrm = u_nmat * in_nrm;", "v_nrm = u_nmat * in_nrm;\n    v_uv = in_uv;")
TEX_FRAGMENT_SHADER = FRAGMENT_SHADER.replace("in vec3 v_nrm;", "in vec3 v_nrm;\nin vec2 v_uv;\nuniform sampler2D u_tex;") \
    .replace("hls_channel(lum.b, u_hue - 120.0), 1.0);",
             "hls_channel(lum.b, u_hue - 120.0), 1.0);\n    f_color.rgb *= texture(u_tex, v_uv).rgb;")
assert TEX_VERTEX_SHADER != VERTEX_SHADER and TEX_FRAGMENT_SHADER != FRAGMENT_SHADER

_CTX = None
_AVAILABLE = None


def _context():
    global _CTX
    if _CTX is None:
        import moderngl
        _CTX = moderngl.create_standalone_context(require=330, backend="egl")
    return _CTX


def gl_available() -> bool:
    """True if moderngl imports and an EGL OpenGL 3.3 context can be made."""
    global _AVAILABLE
    if _AVAILABLE is None:
        try:
            _context()
            _AVAILABLE = True
        except Exception:
            _AVAILABLE = False
    return _AVAILABLE


def renderer_name() -> str:
    return _context().info.get("GL_RENDERER", "?")


def _col_major(m) -> bytes:
    """Row-major numpy matrix (column-vector convention) -> GLSL bytes."""
    return np.ascontiguousarray(np.asarray(m, np.float64).T, np.float32).tobytes()


class GLReference:
    """Offscreen framebuffer (RGBA8 + depth24, no MSAA), the program and
    one uploaded mesh.  draw() renders a frame; read() returns it."""

    def __init__(self, width: int, height: int, textured: bool = False):
        self.ctx = _context()
        self.width, self.height = int(width), int(height)
        self.textured = bool(textured)
        self.tex = None
        if self.textured:
            self.prog = self.ctx.program(vertex_shader=TEX_VERTEX_SHADER, fragment_shader=TEX_FRAGMENT_SHADER)
        else:
            self.prog = self.ctx.program(vertex_shader=VERTEX_SHADER, fragment_shader=FRAGMENT_SHADER)
        self.color_rb = self.ctx.renderbuffer((self.width, self.height), components=4, dtype="f1")
        self.depth_rb = self.ctx.depth_renderbuffer((self.width, self.height))  # DEPTH_COMPONENT24
        self.fbo = self.ctx.framebuffer(color_attachments=[self.color_rb], depth_attachment=self.depth_rb)
        self.vao = self.vbo = self.ibo = None
        self.n_indices = 0
        self.background = (0.0, 0.0, 0.0)

    # -- state ------------------------------------------------------------
    def set_mesh(self, mesh):
        for o in (self.vao, self.vbo, self.ibo):
            if o is not None:
                o.release()
        self.vao = self.vbo = self.ibo = None
        self.n_indices = int(mesh.faces.size)
        if self.n_indices == 0:
            return
        if self.textured:
            # texture coordinates are per face corner (manna Mesh.uv): one
            # vertex per corner
            f = mesh.faces.reshape(-1)
            data = np.empty((len(f), 8), np.float32)
            data[:, :3] = mesh.positions[f]
            data[:, 3:6] = mesh.normals[f]
            data[:, 6:] = mesh.uv.reshape(-1, 2)
            self.vbo = self.ctx.buffer(data.tobytes())
            self.ibo = self.ctx.buffer(np.arange(len(f), dtype=np.uint32).tobytes())
            self.vao = self.ctx.vertex_array(self.prog, [(self.vbo, "3f 3f 2f", "in_pos", "in_nrm", "in_uv")],
                                             index_buffer=self.ibo, index_element_size=4)
            return
        data = np.empty((mesh.n_vertices, 6), np.float32)
        data[:, :3] = mesh.positions
        data[:, 3:] = mesh.normals
        self.vbo = self.ctx.buffer(data.tobytes())
        self.ibo = self.ctx.buffer(np.ascontiguousarray(mesh.faces, np.uint32).tobytes())
        self.vao = self.ctx.vertex_array(self.prog, [(self.vbo, "3f 3f", "in_pos", "in_nrm")],
                                         index_buffer=self.ibo, index_element_size=4)

    def set_texture(self, img, wrap: str = "repeat", filt: str = "nearest"):
        """img (h, w, 3) uint8, row 0 the image's top (OBJ: v = 0 at the
        bottom, GL's first row); no mipmaps."""
        import moderngl
        if self.tex is not None:
            self.tex.release()
        h, w = img.shape[:2]
        data = np.ascontiguousarray(np.asarray(img, np.uint8)[::-1])
        self.tex = self.ctx.texture((w, h), 3, data.tobytes(), alignment=1)
        f = moderngl.NEAREST if filt == "nearest" else moderngl.LINEAR
        self.tex.filter = (f, f)
        self.tex.repeat_x = self.tex.repeat_y = wrap == "repeat"
        self.tex.use(0)
        self._set("u_tex", 0)

    def set_frame(self, cfg: dict, model, view, proj):
        """Matrices, lights (to eye space by the view's rotation), material, colour."""
        model, view, proj = (np.asarray(a, np.float64) for a in (model, view, proj))
        mv = view @ model
        sc = cfg["scene"]
        lights = sc["lights"]
        dirs = np.zeros((MAX_LIGHTS, 3))
        cols = np.zeros((MAX_LIGHTS, 3))
        for k, lt in enumerate(lights):
            d = view[:3, :3] @ np.asarray(lt["direction"], np.float64)
            dirs[k] = d / np.linalg.norm(d)
            cols[k] = lt.get("color", [1.0, 1.0, 1.0])
        m = sc["material"]
        self._write("u_mv", _col_major(mv))
        self._write("u_proj", _col_major(proj))
        self._write("u_nmat", _col_major(np.linalg.inv(mv[:3, :3]).T))
        self._write("u_ldir", dirs.astype(np.float32).tobytes())
        self._write("u_lcol", cols.astype(np.float32).tobytes())
        self._set("u_nlights", len(lights))
        self._set("u_mat", (m["ka"], m["kd"], m["ks"], m["shininess"]))
        self._set("u_local_viewer", bool(cfg["visa"]["local_viewer"]))
        self._set("u_hue", float(sc["hue"]))
        self._set("u_sat", float(sc["saturation"]))
        self.background = tuple(float(c) for c in cfg["display"]["background"])

    def _set(self, name, value):
        if name in self.prog:  # the GLSL compiler drops unused uniforms
            self.prog[name].value = value

    def _write(self, name, data: bytes):
        if name in self.prog:
            self.prog[name].write(data)

    # -- frame --------------------------------------------------------------
    def draw(self):
        ctx = self.ctx
        self.fbo.use()
        ctx.viewport = (0, 0, self.width, self.height)
        ctx.disable(ctx.BLEND)
        ctx.enable(ctx.DEPTH_TEST | ctx.CULL_FACE)
        ctx.depth_func = "<"
        ctx.front_face = "ccw"
        ctx.cull_face = "back"
        self.fbo.clear(*self.background, 0.0, depth=1.0)
        if self.vao is not None:
            self.vao.render(ctx.TRIANGLES, vertices=self.n_indices)

    def finish(self):
        self.ctx.finish()

    def read(self):
        """(H, W, 3) uint8 with row 0 at the top, (H, W) bool coverage."""
        raw = self.fbo.read(components=4, dtype="f1", alignment=1)
        img = np.frombuffer(raw, np.uint8).reshape(self.height, self.width, 4)[::-1]
        return np.ascontiguousarray(img[:, :, :3]), img[:, :, 3] > 0

    def release(self):
        for o in (self.vao, self.vbo, self.ibo, self.fbo, self.color_rb, self.depth_rb, self.prog, self.tex):
            if o is not None:
                o.release()


def render_mesh(cfg: dict, mesh, model, view, proj):
    """One frame of `mesh` under (model, view, proj): (rgb, mask); a scene
    with scene.texture through the textured program."""
    d = cfg["display"]
    sc = cfg["scene"]
    gl = GLReference(d["width"], d["height"], textured=bool(sc.get("texture")))
    try:
        gl.set_mesh(mesh)
        gl.set_frame(cfg, model, view, proj)
        if gl.textured:
            from visa.texture import image_of
            gl.set_texture(image_of(sc["texture"]), sc["texture_wrap"], sc["texture_filter"])
        gl.draw()
        return gl.read()
    finally:
        gl.release()


def scene_inputs(cfg: dict, frame: int = 0):
    """(mesh, model, view, proj) exactly as the emulator renders channel 0."""
    from manna.channels import channels
    from manna.scene import load_scene_mesh, model_at
    from manna.scene import calibration_camera
    view0, proj0 = calibration_camera(cfg)
    mesh = load_scene_mesh(cfg, view0, proj0)
    ch = channels(cfg)[0]
    return mesh, model_at(cfg, frame), ch.view, ch.proj


def render_gl(cfg: dict, frame: int = 0):
    """The reference image of channel 0 of `frame`: (rgb, mask)."""
    return render_mesh(cfg, *scene_inputs(cfg, frame))


def time_gl(cfg: dict, repeats: int = 10, frame: int = 0, inputs=None) -> dict:
    """Median wall ms per frame of clear + draw + glFinish, and of the
    readback (glReadPixels), over `repeats` frames after one warm-up.
    Context creation, shader compilation and mesh upload are excluded.
    inputs: (mesh, model, view, proj) if already built."""
    mesh, model, view, proj = inputs if inputs is not None else scene_inputs(cfg, frame)
    d = cfg["display"]
    gl = GLReference(d["width"], d["height"])
    try:
        gl.set_mesh(mesh)
        gl.set_frame(cfg, model, view, proj)
        gl.draw()
        gl.finish()
        _, mask = gl.read()
        draw, read = [], []
        for _ in range(max(1, int(repeats))):
            t0 = time.perf_counter()
            gl.draw()
            gl.finish()
            t1 = time.perf_counter()
            gl.read()
            t2 = time.perf_counter()
            draw.append((t1 - t0) * 1e3)
            read.append((t2 - t1) * 1e3)
        return {"draw_ms": statistics.median(draw), "readback_ms": statistics.median(read),
                "covered": int(mask.sum()), "triangles": int(mesh.n_faces)}
    finally:
        gl.release()


def unit_transform(positions) -> list[list[float]]:
    """Model matrix (row-major nested lists, for scene.transform) that
    centres the bounding box of `positions` at the origin and scales its
    bounding sphere to radius 1: frames a file mesh for the default camera."""
    p = np.asarray(positions, np.float64)
    lo, hi = p.min(axis=0), p.max(axis=0)
    s = 2.0 / float(np.linalg.norm(hi - lo))
    t = np.eye(4)
    t[:3, :3] *= s
    t[:3, 3] = -s * (lo + hi) / 2.0
    return t.tolist()


# --- agreement metrics --------------------------------------------------------

def coverage_agreement(mask_a, mask_b) -> float:
    """|A and B| / |A or B| (1.0 when both are empty)."""
    a, b = np.asarray(mask_a, bool), np.asarray(mask_b, bool)
    union = int((a | b).sum())
    return 1.0 if union == 0 else int((a & b).sum()) / union


def masked_psnr(img_a, img_b, mask) -> float:
    """PSNR (dB, peak 255) of RGB over the pixels in mask; inf if identical."""
    m = np.asarray(mask, bool)
    if not m.any():
        return math.inf
    d = img_a[m].astype(np.float64) - img_b[m].astype(np.float64)
    mse = float(np.mean(d * d))
    return math.inf if mse == 0.0 else 10.0 * math.log10(255.0 ** 2 / mse)


def compare(img_a, mask_a, img_b, mask_b) -> dict:
    """Coverage agreement over the union and PSNR over the intersection,
    plus what a failure report needs."""
    a, b = np.asarray(mask_a, bool), np.asarray(mask_b, bool)
    both = a & b
    diff = np.abs(img_a.astype(np.int16) - img_b.astype(np.int16)).max(axis=-1)
    return {
        "coverage": coverage_agreement(a, b),
        "psnr": masked_psnr(img_a, img_b, both),
        "union": int((a | b).sum()),
        "only_a": int((a & ~b).sum()),
        "only_b": int((b & ~a).sum()),
        "max_abs": int(diff[both].max()) if both.any() else 0,
        "over_4": int((diff[both] > 4).sum()),
    }
