"""The VISA rendering processor + frame buffer system, one instance per
channel.  Holds the hardware state (z-memory, frame counter memory, frame
counter, reflectance-map memories, tables, bank timers) and the virtual
clock of the timing model; renders batches of packed parameter sets.
"""
from __future__ import annotations

import numpy as np

from . import extension, paramset, texture
from .errors import ParamsetError
from .fast.kernel import (C_IDLE_PS, C_HIDDEN, C_PIXELS, C_SCANLINES, C_SCREENED, C_STALL_PS,
                          C_TEX_STALL_PS, C_TEXELS, C_TRIS, C_WRITTEN, C_ZCMP, C_ZSKIP, N_COUNTERS,
                          render_batch)
from .fast.normal_shader import atan_runs
from .framebuffer import BANKS, SEQUENCES, FrameBuffer
from .hls import HLSTable
from .normal_shader import atan_table, zn_rim_factor
from .scanline import check_region
from .shading import EXTENDED_MODES, MODE_FAST_PHONG, MODE_PHONG
from .state import as_int, copy_into
from .zfilter import ZFilter

# stand-ins for the arrays a batch's modes do not read
_NO_SIDE = np.zeros((1, 3, 9))
_NO_COEF = np.zeros((0, 1, 2, 6), np.int64)
_NO_VDIR = np.zeros((0, 3))
_NO_SPEC = np.zeros(1)
_NO_TOFF = np.zeros((0, 2), np.int64)
_NO_TPL = np.zeros((0, 3, 3), np.int64)

RM_SLOTS = 8
from simtime import to_seconds, to_ticks


class FastVisa:
    """The VISA rendering processor on the fast path: the numba span kernel
    (visa.fast) behind the stages' interface, bit for bit what the scalar
    reference (visa.reference.ReferenceVisa) computes.  shade False: timing only (studies that need no image: the colour
    computation and the frame-buffer colour write are skipped; every
    counter and virtual time is the same as with shading)."""

    def __init__(self, cfg: dict, lighting=None, shade: bool = True):
        d, v = cfg["display"], cfg["visa"]
        self.width, self.height = int(d["width"]), int(d["height"])
        self._region = (0, 0, self.width, self.height)
        bg = np.rint(np.asarray(d["background"], np.float64) * 255).astype(np.uint8)
        self.fb = FrameBuffer(self.width, self.height, bg)
        self.zf = ZFilter(self.width, self.height, int(v["fcm_bits"]))
        self.rm_size = int(v["rm_size"])
        self.atan_bits = int(v["atan_bits"])
        self.atan_tab = atan_table(self.rm_size, self.atan_bits)
        self.zn_k = zn_rim_factor(self.rm_size)
        self.atan_runs, self.atan_centre_hi = atan_runs(self.atan_tab, self.rm_size)
        self.rms = np.zeros((RM_SLOTS, self.rm_size, self.rm_size), np.uint16)
        self.rm_touch = np.zeros((self.rm_size, self.rm_size), np.uint8)   # per frame
        self.hls = HLSTable()
        self.layout = v["paramset_layout"]
        self.local_viewer = bool(v["local_viewer"])
        self.bank_plain = SEQUENCES[v["bank_sequence"]] == 1
        self.t_tri = to_ticks(float(v["t_triangle"]))
        self.t_scan = to_ticks(float(v["t_scanline"]))
        self.t_pix = to_ticks(float(v["t_pixel"]))
        self.t_fbw = to_ticks(float(v["t_fb_write"]))
        self.t_bank = BANKS * self.t_fbw
        self.bank_fifo = int(v["bank_fifo"])
        self.bank_ring = np.zeros((8, self.bank_fifo), np.int64)
        self.bank_head = np.zeros(8, np.int64)
        self.bank_last = np.zeros(9, np.int64)     # 8 banks + the image bus
        # XYZ pipeline: the SI's time per scanline (its clock is the pipeline's),
        # the SI -> PCC FIFO (when the PCC took each entry), [SI clock, head]
        self.t_si = int(v["si_clocks_per_scanline"]) * self.t_pix
        self.si_ring = np.zeros(int(v["si_fifo_depth"]), np.int64)
        self.si_state = np.zeros(2, np.int64)
        self.t_zc = to_ticks(float(v["t_zcompare"]))
        self.rgb_stages = int(v["rgb_stages"])
        self.shade = bool(shade)
        self.counters = np.zeros(N_COUNTERS, np.int64)
        self.t = 0                      # virtual clock, ps
        self.frame_ticks = {}           # the last frame's times, ticks (end_frame)
        self.lights = np.zeros((0, 3))
        self.lcols = np.zeros((0, 3))
        self.mat = np.zeros(4)
        if lighting is not None:
            self.set_lighting(lighting)
        # per RM slot: the lighting registers of modes 2-4 (material, eye-
        # space lights), set when a frame has several map sets; None: one
        # lighting for every parameter set (set_lighting)
        self.slot_lighting = None
        self.frame = 0
        self.rm_entries_loaded = 0
        # the texture unit (visa.texture): its memory holds the scene's
        # textures from the start (loaded with the config, like the tables)
        self.tex = texture.TextureMemory(cfg)
        self.tex_affine = v.get("texture_interp", "perspective") == "affine"
        self.t_texel = to_ticks(float(v.get("t_texel", v["t_pixel"])))

    # -- host interface -------------------------------------------------
    @property
    def region(self) -> tuple[int, int, int, int]:
        """(x0, y0, x1, y1): the pixels [x0, x1) x [y0, y1) this VISA draws
        and times; the full display unless set_region gave a tile."""
        return self._region

    def set_region(self, x0: int, y0: int, x1: int, y1: int):
        """Scissor to one tile of a sort-first split: the VISA still takes
        every parameter set it is sent (each scanline's SI steps), draws
        and times only the region's pixels.  Frame-buffer addresses stay
        full-display.  ValueError unless non-empty and within the display.
        Configuration, not saved by snapshot()."""
        self._region = check_region(self.width, self.height, x0, y0, x1, y1)

    def set_lighting(self, lighting):
        """Only the float64 reference shader reads the lights directly."""
        self.lights = np.ascontiguousarray(lighting.dirs)
        self.lcols = np.ascontiguousarray(lighting.colors)
        self.mat = lighting.material

    def set_slot_lighting(self, slot: int, lighting):
        """The lighting registers modes 2-4 read for parameter sets whose RM
        index is `slot` (the RM index selects them as it selects the map)."""
        if self.slot_lighting is None:
            self.slot_lighting = [None] * RM_SLOTS
        self.slot_lighting[slot] = (np.ascontiguousarray(lighting.dirs),
                                    np.ascontiguousarray(lighting.colors), lighting.material)

    def load_rm(self, slot: int, maps: np.ndarray):
        """Write (C, n, n) maps into RM memories slot..slot+C-1."""
        c = maps.shape[0]
        if slot < 0 or slot + c > RM_SLOTS:
            raise ValueError(f"RM slots {slot}..{slot + c - 1} out of 0..{RM_SLOTS - 1}")
        if maps.shape[1:] != (self.rm_size, self.rm_size):
            raise ValueError(f"RM of shape {maps.shape[1:]} for a {self.rm_size} map")
        self.rms[slot:slot + c] = maps
        self.rm_entries_loaded += int(maps.size)

    def begin_frame(self):
        self.fb.clear_back()

    def render(self, packed: np.ndarray, side: np.ndarray | None = None, fields=None,
               gate=None) -> int:
        """Render a batch of packed rows (parameter sets, each followed by
        its extension record in modes 3/4) or of unpacked fields (the
        extension bytes under fields["ext"]); returns its VISA time in ps
        (self.last_idle: of which waiting at gates, the arrival times of
        batches; self.last_reached[k]: the time the pipeline reached gate k,
        -1 where gate[k] is -1)."""
        self.last_idle = 0
        self.last_reached = None
        if fields is not None:
            f = fields
        elif np.ndim(packed) == 2 and packed.shape[1] > paramset.record_size(self.layout):
            base, ext = extension.split_records(packed, self.layout)     # modes 3/4, texture
            f = paramset.unpack(base, self.layout)
            if texture.is_texture_ext(ext):
                f.update(texture.fields_of(ext))
            else:
                f["ext"] = ext
        else:
            f = paramset.unpack_fast(packed, self.layout)
        n = len(f["ctrl"])
        if n == 0:
            return 0
        modes = paramset.mode_of(f["ctrl"])
        t0 = self.t
        if self.slot_lighting is not None and (modes >= MODE_PHONG).any():
            # modes 2-4 with several map sets: each run of parameter sets of
            # one RM index with that slot's lighting registers
            rmi = (np.asarray(f["ctrl"]) >> paramset.RM_SHIFT) & 7
            cut = np.concatenate([[0], np.nonzero(np.diff(rmi))[0] + 1, [n]])
            idle = 0
            reached = []
            for a, b in zip(cut[:-1], cut[1:]):
                regs = self.slot_lighting[int(rmi[a])]
                sub = {k: v[a:b] for k, v in f.items()}
                self._render(sub, modes[a:b], None if side is None else side[a:b],
                             None if gate is None else gate[a:b], regs)
                idle += self.last_idle
                reached.append(self.last_reached)
            # every run's gates, not the last run's alone (the batch timeline reads them all)
            self.last_idle, self.last_reached = idle, np.concatenate(reached)
        else:
            self._render(f, modes, side, gate, None)
        return self.t - t0

    def _render(self, f, modes, side, gate, regs):
        """One kernel call over fields f; regs: (lights, colours, material)
        for modes 2-4, or None for the renderer's own."""
        n = len(f["ctrl"])
        saved = (self.lights, self.lcols, self.mat)
        if regs is not None:
            self.lights, self.lcols, self.mat = regs
        try:
            coef, vdir, spec = self._extension_args(f, modes, n)
        finally:
            lights, lcols, mat = self.lights, self.lcols, self.mat
            self.lights, self.lcols, self.mat = saved
        # the FB control bit selects the drawing half: force it to the back
        ctrl = (f["ctrl"] & ~paramset.BUF_BIT) | (paramset.BUF_BIT if self.fb.back else 0)
        colour = self.hls.index(f["hue"], f["sat"])
        if side is None:
            if (modes == MODE_PHONG).any():
                raise ParamsetError("phong parameter sets arrived without their side data")
            side = _NO_SIDE      # read only by phong parameter sets (mode 2), none here
        # the kernel returns in each gate the time it reached it
        reached = np.full(n, -1, np.int64) if gate is None else np.array(gate, np.int64)
        hues = f["hue"] * (360.0 / 65536.0)
        sats = f["sat"] / 255.0
        if "tex_id" in f:
            tid, toff, tpl = (np.ascontiguousarray(f[k], np.int64) for k in ("tex_id", "tex_off", "tex_planes"))
        else:
            tid, toff, tpl = None, _NO_TOFF, _NO_TPL     # the kernel without the texture unit
        if tid is not None and len(tid) and int(tid.max()) >= len(self.tex.desc):
            raise ParamsetError(f"texture id {int(tid.max())} of {len(self.tex.desc)} textures in the "
                                "texture memory")
        self.t = render_batch(
            ctrl, f["y0"], f["n1"], f["n2"], f["xref"], f["xl"], f["xr"], f["xm"],
            f["dxlu"], f["dxru"], f["dxll"], f["dxrl"], f["z"], f["dzdx"], f["dzdy"],
            np.ascontiguousarray(f["n"]), np.ascontiguousarray(f["dndx"]), np.ascontiguousarray(f["dndy"]),
            colour, self.width, *self._region, self.zf.zmem, self.zf.fcm, self.zf.fc, self.fb.color,
            self.rms, self.atan_tab, self.rm_size, self.atan_bits, self.hls.array,
            np.ascontiguousarray(side, np.float64), lights, lcols, mat,
            self.local_viewer, hues, sats, coef, vdir, spec,
            self.bank_plain, self.t_tri, self.t_scan, self.t_pix, self.t_fbw, self.t_bank,
            self.bank_ring, self.bank_head, self.bank_last, self.t, self.counters, self.rm_touch,
            self.zn_k, reached,
            self.atan_runs, self.atan_centre_hi,
            self.t_si, self.t_zc, self.si_ring, self.si_state, self.shade,
            np.ascontiguousarray(f["transp"], np.int64),
            tid, toff, tpl, self.tex.words, self.tex.desc, self.tex_affine, self.tex.banks, self.t_texel)
        self.last_idle = int(self.counters[C_IDLE_PS])
        self.last_reached = reached
        self.counters[C_IDLE_PS] = 0

    def _extension_args(self, f, modes, n):
        """Coefficients (fast Phong), view vectors (polar angle) and the
        SPEC table from the batch's extension records, checked; empty
        stand-ins for a batch without them."""
        ext = f.get("ext")
        if ext is None:
            if (modes >= MODE_FAST_PHONG).any():
                raise ParamsetError("mode 3/4 parameter sets arrived without their extension records")
            return _NO_COEF, _NO_VDIR, _NO_SPEC
        mode = int(modes[0])
        if not np.all(modes == mode) or mode not in EXTENDED_MODES:
            raise ParamsetError("a batch with extension records must hold only mode 3 or only "
                                f"mode 4 parameter sets, got modes {sorted(set(modes.tolist()))}")
        ext = np.asarray(ext, np.uint8).reshape(n, -1)
        if mode == MODE_FAST_PHONG:
            coef = extension.unpack_ext(ext, mode)
            vdir = _NO_VDIR
            if coef.shape[1] != max(len(self.lights), 1):
                raise ParamsetError(f"fast-Phong extension for {coef.shape[1]} light(s), "
                                    f"the frame has {len(self.lights)}")
        else:
            vdir = extension.unpack_ext(ext, mode)
            coef = _NO_COEF
        spec = extension.spec_table(float(self.mat[2]), float(self.mat[3]))
        return np.ascontiguousarray(coef), np.ascontiguousarray(vdir), spec

    def restart_clock(self):
        """Virtual time 0 with every unit idle (a distributed run keeps each
        frame's times relative to its start)."""
        self.t = 0
        self.bank_ring[:] = 0
        self.bank_last[:] = 0
        self.si_ring[:] = 0
        self.si_state[0] = 0

    def hold_input(self):
        """The input is busy until the current time (a reflectance-map load):
        the SI takes its next parameter set no earlier."""
        self.si_state[0] = max(int(self.si_state[0]), self.t)

    def end_frame(self) -> dict:
        """Pipeline drain, Z-filter segment init, FC += 1, buffer swap;
        returns frame stats."""
        # the last pixel leaves the RGB pipeline's stages (Figure 2) before
        # the Z-filter, beside its last stage, is done with the frame
        drain = self.rgb_stages * self.t_pix
        self.t += drain
        init_entries = self.zf.end_frame()
        # the FCM segment is written one entry per pipeline clock
        self.t += init_entries * self.t_pix
        # the next frame's parameter sets come after the swap: no SI run-ahead
        self.si_state[0] = self.t
        self.fb.swap()
        c = self.counters
        # the frame's times as the model keeps them, integer ticks (the
        # stats' ``_s`` below are formed from these, for reporting only)
        self.frame_ticks = {"fb_stall": int(c[C_STALL_PS]), "texture_stall": int(c[C_TEX_STALL_PS]),
                            "fcm_init": init_entries * self.t_pix, "pipeline_drain": drain}
        st = {
            "parameter_sets": int(c[C_TRIS]),
            "scanlines": int(c[C_SCANLINES]),
            "pixels_generated": int(c[C_PIXELS]),
            "pixels_written": int(c[C_WRITTEN]),
            "pixels_hidden": int(c[C_HIDDEN]),
            "pixels_screened": int(c[C_SCREENED]),
            "z_comparisons": int(c[C_ZCMP]),
            "z_comparisons_skipped": int(c[C_ZSKIP]),
            "fb_stall_s": to_seconds(int(c[C_STALL_PS])),
            "fcm_init_entries": init_entries,
            "fcm_init_s": to_seconds(init_entries * self.t_pix),
            "pipeline_drain_s": to_seconds(drain),
            "rm_entries_loaded": self.rm_entries_loaded,
            "rm_cells_addressed": int(self.rm_touch.sum()),
            "texels_fetched": int(c[C_TEXELS]),
            "texture_stall_s": to_seconds(int(c[C_TEX_STALL_PS])),
        }
        self.rm_touch[:] = 0
        self.counters[:] = 0
        self.rm_entries_loaded = 0
        self.frame += 1
        return st

    # -- checkpoints (mannavisa/system/checkpoint.py) ---------------------
    def snapshot(self) -> dict:
        """The hardware state a frame boundary carries over: Z-filter (z
        memory, FCM, FC), the eight RM memories (the next frame's maps
        already loaded into the other bank), bank timers, the SI's FIFO
        ring and clock, counters, clock.
        Tables built from the config (atan, HLS) are not saved, nor the
        region: configuration the caller sets at construction, before any
        restore (set_region)."""
        return {"zfilter": self.zf.snapshot(), "framebuffer": self.fb.snapshot(),
                "rms": self.rms, "rm_touch": self.rm_touch, "bank_ring": self.bank_ring,
                "bank_head": self.bank_head, "bank_last": self.bank_last, "counters": self.counters,
                "si_ring": self.si_ring, "si_state": self.si_state,
                "t": int(self.t), "frame": int(self.frame), "rm_entries_loaded": int(self.rm_entries_loaded)}

    def restore(self, s: dict) -> None:
        self.zf.restore(s["zfilter"])
        self.fb.restore(s["framebuffer"])
        for k, what in (("rms", "RM memories"), ("rm_touch", "RM cells addressed"),
                        ("bank_ring", "bank queues"), ("bank_head", "bank queue heads"),
                        ("bank_last", "bank timers"), ("counters", "counters"),
                        ("si_ring", "scanline FIFO"), ("si_state", "scanline initializer state")):
            copy_into(getattr(self, k), s[k], what)
        self.t = as_int(s["t"], "VISA clock")
        self.frame = as_int(s["frame"], "VISA frame")
        self.rm_entries_loaded = as_int(s["rm_entries_loaded"], "RM entries loaded")

    def image(self) -> np.ndarray:
        """The half video shows (the frame just finished)."""
        return self.fb.image()
