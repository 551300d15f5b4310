"""Hardening, part 2: fuzzing every input the emulator reads.

Inputs: OBJ and PLY meshes (manna/mesh/), TOML configs and --set
overrides (mannavisa/config/), msgpack wire envelopes (network/host/wire.py,
mannavisa/system/protocol.py) and the envelopes the run driver exchanges between
ranks (mannavisa/system/run.py).  Each generator below builds an input from a
`random.Random` (structured: a valid input, then mutated at the level of
lines, tokens, fields and bytes); each target classifies it:

* "accepted": the loader returned something that satisfies its
  invariants (finite unit normals, faces in range, a config that dumps
  back to itself, arrays of the declared shapes); accepted meshes are also
  pushed through geometry, setup and the VISA kernel; a run-driver
  message that is accepted must leave the frame (every image, every
  statistic) as the clean run has it, unless the mutation only changed
  values (the same fields of the same types: a sender's wrong number that
  no receiver can tell from a right one); an accepted message of another
  shape that changes the frame is silent corruption, a crash;
* "rejected": the loader raised an input error (mannavisa.errors.INPUT_ERRORS:
  a UserError, the mesh loader's manna MeshError, a network WireError) whose
  user_message is ONE printable line that names the file (or the --set, or
  the sender) and says what is wrong;
* anything else is a crash (`Crash`), with the input attached.

The tests here run each target under hypothesis (bounded: max_examples
and a deadline per example); benchmarks/fuzz_campaign.py runs the same
generators and targets for a set time per input and prints the counts.

Also here: static checks that nothing in manna/, visa/, network/,
mannavisa/ unpickles or evaluates anything, that every msgpack decode
goes through network/host/wire.py with size limits set on the unpacker, and
what the protocol accepts that the VISA kernel must still render safely
(rows off the display, RM addresses out of range: once out-of-bounds
writes and reads).  Bugs still open are strict xfails, and the fuzz tests
tolerate exactly the crash signatures listed in KNOWN (each pinned by one
of those xfails); anything else fails.
"""
from __future__ import annotations

import ast
import io
import json
import math
import os
import random
import struct
import subprocess
import sys
import tempfile
import traceback
import warnings
from contextlib import redirect_stderr, redirect_stdout
from pathlib import Path

import msgpack
import numpy as np
import pytest
from hypothesis import HealthCheck, Phase, given, settings
from hypothesis import strategies as st

import runutil as U
import wire_kinds  # noqa: F401  (the test-only envelope kinds)

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("manna", "visa", "network", "mannavisa")
MAX_LINE = 400          # a "clear" one-line message: the reason, not a dump of the input


class Crash(Exception):
    """A target did something other than accept or reject cleanly."""


def _one_line(msg: str, *names: str) -> None:
    if "\n" in msg or "\r" in msg:
        raise Crash(f"error message spans several lines: {msg[:300]!r}")
    if not msg.isprintable():
        raise Crash(f"error message has unprintable characters: {msg[:300]!r}")
    if not any(n in msg for n in names):
        raise Crash(f"error message names none of {names}: {msg[:300]!r}")
    if len(msg) > MAX_LINE + max(len(n) for n in names):
        raise Crash(f"error message of {len(msg)} characters (not one clear line): {msg[:200]!r}...")
    rest = msg
    for n in names:
        rest = rest.replace(n, "")
    if len(rest.strip(" :")) < 5:
        raise Crash(f"error message does not say what is wrong: {msg!r}")


# ============================================================ OBJ
_NUMS = ["0", "1", "-1", "0.5", "1e3", "-2.5e-3", "1e400", "-1e400", "nan", "inf", "-inf", "1e-320",
         "+1", "1_0", "0x10", "1.", ".5", "--1", "1e", "", "１", "\u0661", "9" * 40, "1e308", "-0"]
_IDX = ["1", "2", "3", "-1", "-2", "0", "4", "99", "-99", "1/1", "1//1", "1/1/1", "2/2/2", "/1", "1/",
        "1//", "1/x", "1/1/1/1", "x", "99999999999999999999999", "-9223372036854775809", "3.0", "1e0"]
_OBJ_KEYS = ["v", "vn", "vt", "f", "o", "g", "s", "usemtl", "mtllib", "l", "p", "#", "vp", "bogus", "F", "V",
             "fo", "curv", "\x00", "end"]


def _obj_seed(rng: random.Random) -> list[str]:
    nv = rng.randint(3, 9)
    lines = [f"# seed {rng.random()}"]
    lines += [f"v {rng.uniform(-2, 2):.6g} {rng.uniform(-2, 2):.6g} {rng.uniform(-2, 2):.6g}"
              + (f" {rng.uniform(0.5, 2):.3g}" if rng.random() < 0.1 else "") for _ in range(nv)]
    nn = rng.randint(0, 4)
    lines += [f"vn {rng.uniform(-1, 1):.4g} {rng.uniform(-1, 1):.4g} {rng.uniform(-1, 1):.4g}" for _ in range(nn)]
    nt = rng.randint(0, 3)
    lines += [f"vt {rng.random():.3g} {rng.random():.3g}" for _ in range(nt)]
    form = rng.choice(["v", "v/t", "v//n", "v/t/n", "neg"])
    for _ in range(rng.randint(1, 8)):
        k = rng.choice([3, 3, 3, 4, 5, 7])
        corners = []
        for _ in range(k):
            v = rng.randint(1, nv)
            if form == "neg":
                corners.append(str(v - nv - 1))
            elif form == "v/t" and nt:
                corners.append(f"{v}/{rng.randint(1, nt)}")
            elif form == "v//n" and nn:
                corners.append(f"{v}//{rng.randint(1, nn)}")
            elif form == "v/t/n" and nt and nn:
                corners.append(f"{v}/{rng.randint(1, nt)}/{rng.randint(1, nn)}")
            else:
                corners.append(str(v))
        lines.append("f " + " ".join(corners))
    if rng.random() < 0.3:
        lines.insert(rng.randrange(len(lines)), rng.choice(["o thing", "g a b", "s off", "usemtl m",
                                                          "mtllib x.mtl", "l 1 2", "p 1"]))
    return lines


def _mutate_text_lines(rng, lines, keys, nums, idx):
    for _ in range(rng.choice([0, 1, 1, 2, 3, 5])):
        op = rng.randrange(9)
        i = rng.randrange(len(lines)) if lines else 0
        if op == 0 and lines:
            del lines[i]
        elif op == 1 and lines:
            lines.insert(i, lines[i])
        elif op == 2:
            key = rng.choice(keys)
            lines.insert(i, " ".join([key] + [rng.choice(nums + idx) for _ in range(rng.randint(0, 5))]))
        elif op == 3 and lines:
            toks = lines[i].split(" ")
            j = rng.randrange(len(toks))
            toks[j] = rng.choice(nums + idx + keys)
            lines[i] = " ".join(toks)
        elif op == 4 and lines:
            lines[i] = lines[i] + rng.choice([" \\", "\\", "\r", "\t", " # c", "\x00", "\x0b", "  "])
        elif op == 5 and lines:
            j = rng.randrange(len(lines))
            lines[i], lines[j] = lines[j], lines[i]
        elif op == 6 and lines:
            toks = lines[i].split(" ")
            lines[i] = " ".join(toks[:rng.randrange(len(toks) + 1)])
        elif op == 7:
            lines.insert(i, "".join(chr(rng.choice([rng.randrange(32, 127), rng.randrange(0, 32),
                                                    rng.randrange(128, 0x3000)])) for _ in range(rng.randint(1, 12))))
        else:
            lines.append("")
    return lines


def _mutate_bytes(rng, data: bytes, n_max=4) -> bytes:
    b = bytearray(data)
    for _ in range(rng.randint(1, n_max)):
        op = rng.randrange(4)
        if op == 0 and b:
            b[rng.randrange(len(b))] = rng.randrange(256)
        elif op == 1 and b:
            i = rng.randrange(len(b))
            del b[i:i + rng.randint(1, 16)]
        elif op == 2:
            i = rng.randint(0, len(b))
            b[i:i] = bytes(rng.randrange(256) for _ in range(rng.randint(1, 8)))
        elif b:
            b = b[:rng.randrange(len(b))]
    return bytes(b)


def gen_obj(rng: random.Random) -> bytes:
    lines = _mutate_text_lines(rng, _obj_seed(rng), _OBJ_KEYS, _NUMS, _IDX)
    sep = rng.choice(["\n", "\n", "\r\n"])
    data = (sep.join(lines) + rng.choice([sep, ""])).encode("utf-8", "surrogatepass")
    if rng.random() < 0.05:
        data = b"\xef\xbb\xbf" + data
    if rng.random() < 0.15:
        data = _mutate_bytes(rng, data)
    return data


# ============================================================ PLY
_PTYPES = ["char", "uchar", "short", "ushort", "int", "uint", "float", "double",
           "int8", "uint8", "int16", "uint16", "int32", "uint32", "float32", "float64"]
_BAD_PTYPES = ["int64", "long", "str", "", "list", "float16"]
_PFMT = {"char": "b", "int8": "b", "uchar": "B", "uint8": "B", "short": "h", "int16": "h", "ushort": "H",
         "uint16": "H", "int": "i", "int32": "i", "uint": "I", "uint32": "I", "float": "f", "float32": "f",
         "double": "d", "float64": "d"}


def _ply_value(rng, t, kind):
    """A value of PLY type t: mostly sensible for its role, sometimes not."""
    c = _PFMT[t]
    lo, hi = {"b": (-128, 127), "B": (0, 255), "h": (-2 ** 15, 2 ** 15 - 1), "H": (0, 2 ** 16 - 1),
              "i": (-2 ** 31, 2 ** 31 - 1), "I": (0, 2 ** 32 - 1)}.get(c, (None, None))
    if kind == "index":
        v = rng.choice([0, 1, 2, 3, rng.randint(0, 6), -1, 99, hi if hi is not None else 1e30])
    elif kind == "count":
        v = rng.choice([3, 3, 3, 4, 5, 0, 1, 2, 255, rng.randint(0, 9)])
    else:
        v = rng.choice([rng.uniform(-2, 2), rng.uniform(-2, 2), 0.0, 1.0, float("nan"), float("inf"), 1e38, -1e30])
    if lo is not None:
        if isinstance(v, float) and not math.isfinite(v):
            v = hi
        v = min(max(int(v), lo), hi)
    return v


def gen_ply(rng: random.Random) -> bytes:
    fmt = rng.choice(["ascii", "binary_little_endian", "binary_big_endian"])
    end = {"ascii": None, "binary_little_endian": "<", "binary_big_endian": ">"}[fmt]
    nv, nf = rng.randint(0, 8), rng.randint(0, 6)
    vtype = rng.choice(["float", "float", "double", "int", "uchar", "short"])
    vprops = [(vtype, "x"), (vtype, "y"), (vtype, "z")]
    if rng.random() < 0.4:
        vprops += [("float", "nx"), ("float", "ny"), ("float", "nz")]
    if rng.random() < 0.3:
        vprops.insert(rng.randrange(len(vprops) + 1), (rng.choice(_PTYPES), rng.choice(["red", "s", "conf"])))
    ctype = rng.choice(["uchar", "uchar", "int", "uint", "char", "ushort"])
    itype = rng.choice(["int", "int", "uint", "short", "uchar", "int8"])
    fname = rng.choice(["vertex_indices", "vertex_indices", "vertex_index"])
    elems = [("vertex", nv, [("s", p) for p in vprops]), ("face", nf, [("l", (ctype, itype, fname))])]
    if rng.random() < 0.2:
        elems.insert(rng.randrange(3), ("edge", rng.randint(0, 3), [("s", ("int", "vertex1")), ("s", ("int", "vertex2"))]))
    if rng.random() < 0.1:
        elems[1] = ("face", nf, [("s", ("uchar", "flags")), ("l", (ctype, itype, fname)), ("l", ("uchar", "float", "tex"))])
    # header lines
    head = ["ply", f"format {fmt} 1.0"]
    if rng.random() < 0.3:
        head.append("comment made by the fuzzer")
    for name, n, props in elems:
        head.append(f"element {name} {n}")
        for kind, p in props:
            head.append(f"property {p[0]} {p[1]}" if kind == "s" else f"property list {p[0]} {p[1]} {p[2]}")
    head.append("end_header")
    # body, consistent with the header
    rows = []
    for name, n, props in elems:
        for _ in range(n):
            row = []
            for kind, p in props:
                if kind == "s":
                    row.append((p[0], _ply_value(rng, p[0], "coord" if name == "vertex" else "index")))
                else:
                    k = _ply_value(rng, p[0], "count")
                    k = k if k < 32 else rng.choice([k, 3])
                    row.append((p[0], k))
                    row += [(p[1], _ply_value(rng, p[1], "index" if p[2] != "tex" else "coord")) for _ in range(max(k, 0))]
            rows.append(row)
    # header mutations
    for _ in range(rng.choice([0, 0, 0, 1, 2])):
        i = rng.randrange(1, len(head))
        op = rng.randrange(8)
        if op == 0:
            head[i] = head[i].replace("float", rng.choice(_BAD_PTYPES)).replace("uchar", rng.choice(_BAD_PTYPES))
        elif op == 1 and head[i].startswith("element") and len(head[i].split()) == 3:
            parts = head[i].split()
            parts[2] = rng.choice(["-1", "x", "4000000000", "9" * 30, str(int(parts[2]) + rng.choice([-1, 1, 100]))])
            head[i] = " ".join(parts)
        elif op == 2:
            del head[i]
        elif op == 3:
            head.insert(i, rng.choice(["format ascii 2.0", "format binary 1.0", "element", "property float",
                                       "property list uchar int", "obj_info x", "bogus line", "end_header x",
                                       "property list float int vertex_indices", "element vertex 1 2"]))
        elif op == 4:
            head[i] = head[i] + rng.choice(["\r", " ", "\t"])
        elif op == 5:
            j = rng.randrange(1, len(head))
            head[i], head[j] = head[j], head[i]
        elif op == 6:
            head[0] = rng.choice(["ply", "plyx", "PLY", " ply", "ply\r"])
        else:
            head.insert(i, "property int extra")
    sep = "\r\n" if rng.random() < 0.1 else "\n"
    data = sep.join(head).encode("latin-1") + sep.encode()
    if end is None:
        body = "\n".join(" ".join(repr(v) if isinstance(v, float) else str(v) for _, v in row) for row in rows)
        data += body.encode() + b"\n"
    else:
        out = bytearray()
        for row in rows:
            for t, v in row:
                c = _PFMT[t]
                try:
                    out += struct.pack(end + c, v if c in "fd" else int(v))
                except (struct.error, OverflowError, ValueError):
                    out += struct.pack(end + c, 0)
        data += bytes(out)
    if rng.random() < 0.25:
        data = data[:len(data) - len(data) // 10] if rng.random() < 0.5 else _mutate_bytes(rng, data)
    if rng.random() < 0.05:
        data += bytes(rng.randrange(256) for _ in range(rng.randint(1, 40)))
    return data


# ============================================================ mesh targets
def _check_mesh(mesh):
    p, n, f = mesh.positions, mesh.normals, mesh.faces
    if not (p.ndim == 2 and p.shape[1] == 3 and n.shape == p.shape and f.ndim == 2 and f.shape[1] == 3):
        raise Crash(f"mesh arrays of shapes {p.shape} {n.shape} {f.shape}")
    if not np.isfinite(p).all():
        raise Crash("accepted mesh has non-finite positions")
    if len(n) and not (np.isfinite(n).all() and np.allclose(np.linalg.norm(n, axis=1), 1.0, atol=1e-6)):
        raise Crash("accepted mesh has normals that are not finite unit vectors")
    if f.dtype != np.int32 or (len(f) and (f.min() < 0 or f.max() >= len(p))):
        raise Crash("accepted mesh has face indices out of range")


_RENDER_CFG = {}


def _render_mesh(mesh):
    """Geometry, setup and the VISA kernel on the accepted mesh: no
    exception, no RuntimeWarning, a frame of the configured size."""
    from manna.channels import channels
    from manna.pipeline import node_frame
    from manna.reflectance import Lighting
    from mannavisa.config import load_config
    from visa.renderer import FastVisa
    if not _RENDER_CFG:
        cfg = load_config(None, ["display.width=32", "display.height=24", "visa.rm_size=45"])
        ch = channels(cfg)[0]
        lt = Lighting(cfg, ch.view)
        vr = FastVisa(cfg, lt)
        from manna.reflectance import reflectance_maps
        vr.load_rm(0, reflectance_maps(lt, 45))
        _RENDER_CFG.update(cfg=cfg, ch=ch, lt=lt, vr=vr)
    c = _RENDER_CFG
    with warnings.catch_warnings():
        warnings.simplefilter("error", RuntimeWarning)
        out = node_frame(mesh, c["cfg"], c["lt"], np.eye(4), c["ch"].view, c["ch"].proj)
        c["vr"].begin_frame()
        c["vr"].render(out.packed, out.side)
        c["vr"].end_frame()


def _mesh_target(suffix):
    def target(data: bytes, render: bool = True) -> str:
        from manna.errors import MeshError
        from manna.mesh import load_mesh
        from mannavisa.errors import user_message
        with tempfile.TemporaryDirectory() as d:
            path = Path(d) / f"fuzz{suffix}"
            path.write_bytes(data)
            try:
                with warnings.catch_warnings():
                    warnings.simplefilter("error")      # a stray warning is a second stderr line
                    mesh = load_mesh(path)
            except MeshError as e:        # the line the application prints for it
                _one_line(user_message(e), str(path))
                return "rejected"
            except Exception as e:
                raise Crash(f"load_mesh raised {type(e).__name__}: {e}\n{traceback.format_exc()}") from None
        _check_mesh(mesh)
        if render:
            try:
                _render_mesh(mesh)
            except Exception as e:
                raise Crash(f"rendering the accepted mesh raised {type(e).__name__}: {e}\n"
                            f"{traceback.format_exc()}") from None
        return "accepted"
    return target


target_obj = _mesh_target(".obj")
target_ply = _mesh_target(".ply")


# ============================================================ TOML configs
def _toml_value_for(rng, key):
    """A TOML value text for a schema key: usually fitting, sometimes not."""
    from mannavisa.config import SHADINGS
    kind = key.kind
    good = rng.random() < 0.9
    if not good:
        return rng.choice(["nan", "inf", "-inf", "1e999", "true", '"x"', "[]", "[1, 2]", "{}", "1979-05-27",
                           "-1", "0", str(2 ** 70), "[[1]]", '"sphere"', "0.0", "'\\u0000'", '"\\u001b[31m"',
                           "12:00:00", '"' + "a" * rng.choice([3, 300]) + '"', "[1, 2, 3]",
                           "[nan, 0, 1]", "[1e300, 1e300, 1e300]"])
    if kind == "float":
        return repr(rng.choice([0.0, 0.5, 1.0, 2.0, 15.0, 45.0, 1e-9, 100.0, rng.uniform(-10, 200)]))
    if kind == "int":
        return str(rng.choice([1, 2, 8, 16, 45, 64, 180, 1024, rng.randint(-5, 9000)]))
    if kind == "bool":
        return rng.choice(["true", "false"])
    if kind == "str":
        return '"' + rng.choice(["sphere", "torus", "spheres", "mono", "stereo", "look-around", "default",
                                 "compact", "wide", "even-odd", "plain", "auto", "single", "clustered",
                                 *SHADINGS, "m.obj", "x.ply", "fong"]) + '"'
    if kind == "vec3":
        return "[" + ", ".join(repr(rng.uniform(-3, 3)) for _ in range(3)) + "]"
    if kind == "mat4":
        return "[" + ", ".join("[" + ", ".join(repr(float(i == j)) for j in range(4)) + "]" for i in range(4)) + "]"
    if kind == "tables":
        return "[" + ", ".join("{direction = [%r, %r, %r]}" % (rng.uniform(-1, 1), 1.0, 0.5)
                               for _ in range(rng.randint(0, 9))) + "]"
    return "0"


def gen_toml(rng: random.Random) -> tuple[bytes, list[str]]:
    from mannavisa.config import SCHEMA
    keys = rng.sample(sorted(SCHEMA), rng.randint(0, 12))
    by_sec = {}
    for k in keys:
        sec, leaf = k.rsplit(".", 1)
        by_sec.setdefault(sec, []).append((leaf, _toml_value_for(rng, SCHEMA[k])))
    lines = []
    style = rng.choice(["tables", "dotted", "mixed"])
    for sec, kv in by_sec.items():
        if style == "dotted" or (style == "mixed" and rng.random() < 0.5):
            lines += [f"{sec}.{k} = {v}" for k, v in kv]
        else:
            lines.append(f"[{sec}]")
            lines += [f"{k} = {v}" for k, v in kv]
    if rng.random() < 0.3:
        for _ in range(rng.randint(1, 3)):
            lines += ["[[scene.lights]]", f"direction = [{rng.uniform(-1, 1)!r}, {rng.choice([0.0, 1.0])!r}, 0.0]"]
            if rng.random() < 0.5:
                lines.append(rng.choice(["color = [1, 1, 1]", "color = [-1, 0, 0]", "colour = [1, 1, 1]",
                                         "color = 3"]))
    lines = _mutate_text_lines(rng, lines, ["[display]", "[camra]", "[[scene.lights]]", "widht", "x.y.z",
                                            '"a.b"', "[scene.material]", "[visa.x]", "= ="],
                               ["1", "nan", '"s"', "[", "]", "{", "}", "'''", '"""'], ["=", "==", "."])
    data = "\n".join(lines).encode("utf-8", "surrogatepass")
    if rng.random() < 0.1:
        data = _mutate_bytes(rng, data)
    overrides = []
    for _ in range(rng.choice([0, 0, 1, 2])):
        k = rng.choice(sorted(SCHEMA) + ["display.widht", "nosection", "a.b.c"])
        overrides.append(rng.choice([f"{k}={_toml_value_for(rng, SCHEMA[k]) if k in SCHEMA else '1'}",
                                     f"{k}", f"{k}=", f" {k} = 2 "]))
    return data, overrides


def target_toml(inp, cli: bool = False) -> str:
    from mannavisa.config import dump_config, load_config
    from mannavisa.errors import ConfigError
    data, overrides = inp
    with tempfile.TemporaryDirectory() as d:
        path = Path(d) / "fuzz.toml"
        path.write_bytes(data)
        try:
            cfg = load_config(path, overrides)
        except ConfigError as e:
            # (a long --set is echoed cut short: its first characters name it)
            _one_line(str(e), str(path), *(f"--set {o[:24]}" for o in overrides))
            if cli:
                _cli_one_line(["render", str(path), "--out", str(Path(d) / "o"), *sum((["--set", o] for o in overrides), [])],
                              str(path), "--set ")
            return "rejected"
        except Exception as e:
            raise Crash(f"load_config raised {type(e).__name__}: {e}\n{traceback.format_exc()}") from None
        try:
            again = load_config(_write(Path(d) / "dump.toml", dump_config(cfg)))
        except Exception as e:
            raise Crash(f"dump_config of an accepted config does not load back: {type(e).__name__}: {e}") from None
        if _strip_mesh(again) != _strip_mesh(cfg):
            raise Crash("dump_config of an accepted config loads back different")
    return "accepted"


def _strip_mesh(cfg):
    c = json.loads(json.dumps(cfg))
    c["scene"]["mesh"] = Path(c["scene"]["mesh"]).name      # re-resolved against the dump's directory
    return c


def _write(p: Path, text: str) -> Path:
    p.write_text(text)
    return p


def _cli_one_line(argv, *names):
    """`mannavisa ARGV` in this process: exit 2 and exactly one stderr line."""
    from mannavisa.cli import main
    err, out = io.StringIO(), io.StringIO()
    with redirect_stderr(err), redirect_stdout(out):
        rc = main(argv)
    lines = [ln for ln in err.getvalue().splitlines() if ln.strip()]
    if rc != 2 or len(lines) != 1 or not lines[0].startswith("mannavisa: error: "):
        raise Crash(f"CLI: exit {rc}, stderr {err.getvalue()[:500]!r}")
    _one_line(lines[0], *names)


# ============================================================ msgpack envelopes
SENDER = "rank 3"
RM = 45


_RECORDED: dict = {}


def _recorded_envelopes():
    """Genuine envelopes of every kind the run driver sends, recorded from
    frames 0 and 1 of a small run (so the fuzzer follows the protocol as
    it is, whatever its current layout)."""
    if _RECORDED:
        return _RECORDED
    from mannavisa.system.run import Run
    from network.host.transport import InprocTransport
    from network.host.wire import decode_envelope

    class Rec(InprocTransport):
        def _keep(self, data):
            kind = decode_envelope(data).kind
            _RECORDED.setdefault(kind, []).append(data)
            if kind == "bundle":
                for item in decode_envelope(data).body["items"]:
                    _RECORDED.setdefault(decode_envelope(item).kind, []).append(item)
            return data

        def alltoall_bytes(self, chunks):
            return [self._keep(c) for c in super().alltoall_bytes(chunks)]

        def gather_bytes(self, d, root=0):
            return [self._keep(x) for x in super().gather_bytes(d, root)]

        def bcast_bytes(self, d, root=0):
            return self._keep(super().bcast_bytes(d, root))

    r = Run(_run_cfg(), Rec())
    r.frames_total = 3
    r.frame(0)
    r.frame(1)
    assert {"bundle", "ps_batch", "rm_block", "descriptors", "schedule", "result"} <= set(_RECORDED), \
        sorted(_RECORDED)
    return _RECORDED


def _valid_envelopes(rng):
    """A genuine envelope of every registered kind: recorded ones, plus a
    parameter-set envelope of random triangles."""
    from manna.setup import setup
    from mannavisa.system import protocol as proto
    from network.host.wire import encode_envelope, pack_array
    envs = {k: rng.choice(v) for k, v in _recorded_envelopes().items()}
    n = rng.randint(0, 4)
    win = np.zeros((n, 3, 4))
    for i in range(n):
        c = np.array([rng.uniform(0, 32), rng.uniform(0, 24)])
        win[i, :, :2] = c + np.array([[0, 0], [rng.uniform(1, 8), rng.uniform(-3, 3)], [rng.uniform(-3, 3), rng.uniform(1, 8)]])
        win[i, :, 2] = [rng.random() for _ in range(3)]
        win[i, :, 3] = 1.0
    if rng.random() < 0.5:
        win = win[:, ::-1].copy()
    packed, keep, _ = setup(win, np.tile([0.0, 0.0, 1.0], (n, 3, 1)), width=32, height=24,
                            mode="reflectance-map", hue_deg=30.0, saturation=0.5)
    side = np.zeros((len(packed), 3, 9)) + 0.5 if rng.random() < 0.3 else None
    k = len(packed)
    envs["ps_batch_random"] = proto.encode_psets(rng.randint(0, 9), 0, 2, 7, packed, "default", side,
                                                 [[7, 0, k]] if k else [])
    envs["rm_block_random"] = proto.encode_rm(1, 0, 2, 9, np.full((rng.choice([1, 3]), RM, RM), 100, np.uint16))
    envs["paramsets"] = encode_envelope("paramsets", 3, {"n": 1, "record_size": 4, "data": b"abcd"})
    envs["array"] = encode_envelope("array", 3, {"name": "a", "array": pack_array(np.arange(6, dtype="<i4").reshape(2, 3))})
    return envs


def _rand_msgpack_value(rng, depth=0):
    c = rng.randrange(12)
    if c == 0:
        return rng.choice([0, 1, -1, 2 ** 63 - 1, -2 ** 63, 2 ** 64 - 1, 255, 65536, 2 ** 31])
    if c == 1:
        return rng.choice([0.0, -0.0, float("nan"), float("inf"), -float("inf"), 1e308, 0.5, 5e-324])
    if c == 2:
        return rng.choice(["", "x", "default", "compact", "wide", "ps_batch", "rm_block", "\x00", "MV", "é" * 3])
    if c == 3:
        return bytes(rng.randrange(256) for _ in range(rng.choice([0, 1, 8, 27 * 8, 96, 100])))
    if c == 4:
        return rng.choice([True, False, None])
    if c == 5 and depth < 4:
        return [_rand_msgpack_value(rng, depth + 1) for _ in range(rng.randrange(5))]
    if c == 6 and depth < 4:
        return {rng.choice(["a", "n", "seq", "rows", "channels", "data", "node", "frame"]):
                _rand_msgpack_value(rng, depth + 1) for _ in range(rng.randrange(3))}
    if c == 7:
        return msgpack.ExtType(rng.randrange(128), b"xy")
    if c == 8 and depth < 4:
        return [[rng.randint(-2, 9), rng.randint(-2, 9), rng.randint(-2, 9)] for _ in range(rng.randrange(3))]
    return rng.randrange(-3, 300)


def _paths(obj, pre=()):
    yield pre
    if isinstance(obj, dict):
        for k, v in obj.items():
            yield from _paths(v, pre + (k,))
    elif isinstance(obj, list):
        for i, v in enumerate(obj):
            yield from _paths(v, pre + (i,))


def mutate_structure(rng, data: bytes) -> bytes:
    """Replace, delete or add one value anywhere in the envelope's msgpack
    tree (what a broken sender emits), re-packed without the schema check."""
    obj = msgpack.unpackb(data, raw=False, strict_map_key=False)
    for _ in range(rng.choice([1, 1, 1, 2, 3])):
        ps_ = list(_paths(obj))
        p = rng.choice(ps_)
        if not p:
            obj = _rand_msgpack_value(rng)
            continue
        cur = obj
        for k in p[:-1]:
            cur = cur[k]
        op = rng.randrange(4)
        if op == 1 and isinstance(cur, dict):
            del cur[p[-1]]
        elif op == 2 and isinstance(cur, dict):
            cur[rng.choice(["extra", "n", "seq", 5, "body"])] = _rand_msgpack_value(rng)
        elif op == 3 and isinstance(cur[p[-1]], bytes) and cur[p[-1]]:
            b = bytearray(cur[p[-1]])
            b[rng.randrange(len(b))] ^= 1 << rng.randrange(8)
            cur[p[-1]] = bytes(b)
        else:
            cur[p[-1]] = _rand_msgpack_value(rng)
        if not isinstance(obj, (dict, list)):
            break
    return msgpack.packb(obj, use_bin_type=True, strict_types=False)


def gen_envelope(rng: random.Random) -> bytes:
    envs = _valid_envelopes(rng)
    kind = rng.choice(sorted(envs))
    data = envs[kind]
    r = rng.random()
    if r < 0.1:
        return data
    if r < 0.55:
        data = mutate_structure(rng, data)
    if r >= 0.45:
        data = _mutate_bytes(rng, data, 3)
    if rng.random() < 0.05:          # a declared length far beyond the envelope
        data = rng.choice([b"\xc6\xff\xff\xff\xff", b"\xdd\xff\xff\xff\xff", b"\xdf\x7f\xff\xff\xff",
                           b"\xdb\xff\xff\xff\xf0"]) + data[:20]
    return data


def target_envelope(data: bytes) -> str:
    from mannavisa.system import protocol as proto
    from mannavisa.errors import user_message
    from network.errors import WireError
    from network.host.wire import decode_envelope
    who = f"manna node 2 ({SENDER})"
    try:
        env = decode_envelope(data, sender_name=SENDER)
        if env.kind in ("ps_batch", "rm_block"):
            kind, body = proto.decode_payload(data, who, RM, "default")
            if kind == "pset":
                n = body["n"]
                if any(len(v) != n for v in body["fields"].values() if not isinstance(v, dict)):
                    raise Crash("decoded parameter-set fields of lengths other than n")
                if body["side"] is not None and body["side"].shape != (n, 3, 9):
                    raise Crash(f"side data of shape {body['side'].shape} for n={n}")
            else:
                if body["maps"].shape[1:] != (RM, RM):
                    raise Crash(f"RM block of shape {body['maps'].shape}")
    except WireError as e:
        _one_line(user_message(e), SENDER, who)
        return "rejected"
    except Crash:
        raise
    except Exception as e:
        raise Crash(f"decode raised {type(e).__name__}: {e}\n{traceback.format_exc()}") from None
    return "accepted"


# ============================================================ run-driver envelopes
_RUN = {}


def _run_cfg():
    from mannavisa.config import load_config
    if "cfg" not in _RUN:
        _RUN["cfg"] = load_config(str(ROOT / "configs" / "mono.toml"),
                                  ["display.width=32", "display.height=24", "system.manna_nodes=2",
                                   "visa.rm_size=45", "scene.polygon_pixels=8", "system.rm_every_frame=true"])
    return _RUN["cfg"]


def _fuzz_transport(rng, call, inner):
    from network.host.transport import InprocTransport

    class FuzzTransport(InprocTransport):
        """One rank; mutates the `call`-th message of the active frame
        (1 bundle of payloads, 2 descriptors, 3 schedule, 4 result)."""
        active = False
        n = 0

        mutated = None          # (before, after) bytes of the mutated envelope

        def _m(self, data):
            if not self.active:
                return data
            self.n += 1
            if self.n != call:
                return data
            if inner:
                obj = msgpack.unpackb(data, raw=False)
                items = obj["body"]["items"]
                if items:
                    i = rng.randrange(len(items))
                    before = items[i]
                    items[i] = (mutate_structure(rng, items[i]) if rng.random() < 0.6
                                else _mutate_bytes(rng, items[i], 2))
                    self.mutated = (before, items[i])
                return msgpack.packb(obj, use_bin_type=True)
            out = mutate_structure(rng, data) if rng.random() < 0.7 else _mutate_bytes(rng, data, 2)
            self.mutated = (data, out)
            return out

        def alltoall_bytes(self, chunks):
            return [self._m(c) for c in super().alltoall_bytes(chunks)]

        def gather_bytes(self, d, root=0):
            return [self._m(x) for x in super().gather_bytes(d, root)]

        def bcast_bytes(self, d, root=0):
            return self._m(super().bcast_bytes(d, root))

    return FuzzTransport()


def gen_run(rng: random.Random, calls=(1, 2, 3, 4)):
    call = rng.choice(calls)
    return (rng.randrange(2 ** 32), call, call == 1 and rng.random() < 0.7)


def target_run(inp) -> str:
    """Frame 1 of a small run with one inter-rank message mutated: it
    renders, or it is refused with a WireError naming the sending rank."""
    from mannavisa.errors import INPUT_ERRORS, user_message
    from mannavisa.system.run import Run
    seed, call, inner = inp
    tp = _fuzz_transport(random.Random(seed), call, inner)
    r = Run(_run_cfg(), tp)
    r.frames_total = 3
    r.frame(0)
    tp.active = True
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("error", RuntimeWarning)     # a stray warning is a second stderr line
            r.frame(1)
    except INPUT_ERRORS as e:
        _one_line(user_message(e), "rank 0", "manna node")
        return "rejected"
    except Exception as e:
        where = traceback.extract_tb(e.__traceback__)[-1]
        raise Crash(f"message {call}{' (payload item)' if inner else ''}: {type(e).__name__}: {e} at "
                    f"{Path(where.filename).name}:{where.lineno} {where.name}") from None
    diffs = _frame_diffs(_frame_outcome(r), _clean_frame())
    if diffs and tp.mutated is not None and _shape(tp.mutated[0]) != _shape(tp.mutated[1]):
        raise Crash(f"message {call}{' (payload item)' if inner else ''}: a malformed envelope was accepted "
                    f"and frame 1 differs from the clean run: {diffs[:3]}")
    return "accepted"


def _frame_outcome(r):
    """What frame 1 of a run produced: every image and its statistics."""
    return {k: v.copy() for k, v in r.images.items()}, U.drop_wall(r.per_frame[-1])


def _clean_frame():
    """Frame 1 of the small run with nothing mutated (computed once)."""
    if "clean" not in _RUN:
        from mannavisa.system.run import Run
        from network.host.transport import InprocTransport
        r = Run(_run_cfg(), InprocTransport())
        r.frames_total = 3
        r.frame(0)
        r.frame(1)
        _RUN["clean"] = _frame_outcome(r)
    return _RUN["clean"]


def _frame_diffs(got, clean) -> list[str]:
    (gi, gs), (ci, cs) = got, clean
    out = [f"image {k}: {'missing' if k not in gi else 'differs'}" for k in sorted(ci)
           if k not in gi or not np.array_equal(gi[k], ci[k])]
    out += [f"image {k}: not in the clean run" for k in sorted(set(gi) - set(ci))]
    if gs != cs:
        out += [f"statistics: {d}" for d in _tree_diffs(gs, cs)]
    return out


def _tree_diffs(a, b, path=""):
    if type(a) is not type(b):
        return [f"{path}: {a!r:.60} vs {b!r:.60}"]
    if isinstance(a, dict):
        out = [f"{path}.{k}: {'extra' if k in a else 'missing'}" for k in sorted(set(a) ^ set(b), key=str)]
        for k in sorted(set(a) & set(b), key=str):
            out += _tree_diffs(a[k], b[k], f"{path}.{k}")
        return out
    if isinstance(a, list):
        if len(a) != len(b):
            return [f"{path}: {len(a)} items vs {len(b)}"]
        return [d for i, (x, y) in enumerate(zip(a, b)) for d in _tree_diffs(x, y, f"{path}[{i}]")]
    return [] if a == b else [f"{path}: {a!r:.60} vs {b!r:.60}"]


def _shape(data: bytes):
    """An envelope's structure: its keys, list lengths and leaf types (byte
    strings with their lengths), none of its values; None if it is not
    msgpack."""
    try:
        obj = msgpack.unpackb(data, raw=False, strict_map_key=False)
    except Exception:                   # noqa: BLE001 - any undecodable input
        return None

    def sh(x):
        if isinstance(x, dict):
            return tuple(sorted(((str(k), type(k).__name__), sh(v)) for k, v in x.items()))
        if isinstance(x, list):
            return ("list", tuple(sh(v) for v in x))
        if isinstance(x, bytes):
            return ("bytes", len(x))
        return type(x).__name__
    return sh(obj)


# ============================================================ the table of targets
TARGETS = {
    "obj": (gen_obj, target_obj),
    "ply": (gen_ply, target_ply),
    "toml": (gen_toml, target_toml),
    "envelope": (gen_envelope, target_envelope),
    "run-payload": (lambda rng: gen_run(rng, (1,)), target_run),
    "run-control": (lambda rng: gen_run(rng, (2, 3, 4)), target_run),
}


#: crashes already pinned down by a strict xfail test below: (input, pattern, test)
KNOWN: list[tuple[str, str, str]] = []     # none open


def classify(name, inp):
    """-> 'accepted' | 'rejected' | 'known: <xfail test>' | 'crash: ...' (never raises)."""
    try:
        return TARGETS[name][1](inp)
    except Crash as e:
        out = f"crash: {e}"
    import re
    for where, pat, test in KNOWN:
        if (where is None or where == name) and re.search(pat, out.split("\n", 1)[0]):
            return f"known: {test}"
    return out


#: HARDENING_EXAMPLES=N runs N examples per input instead (the time-boxed
#: campaign is benchmarks/fuzz_campaign.py)
FUZZ = settings(max_examples=int(os.environ.get("HARDENING_EXAMPLES", "150")), deadline=2000,
                derandomize=True, database=None,
                suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])


def _run_one(name, rnd, allow_known=True):
    inp = TARGETS[name][0](rnd)
    out = classify(name, inp)
    if allow_known and out.startswith("known"):
        return out
    assert not out.startswith(("crash", "known")), f"{name} input {inp!r:.600}\n-> {out}"
    return out


@FUZZ
@given(st.randoms(use_true_random=False))
def test_fuzz_obj(rnd):
    _run_one("obj", rnd)


@FUZZ
@given(st.randoms(use_true_random=False))
def test_fuzz_ply(rnd):
    _run_one("ply", rnd)


@FUZZ
@given(st.randoms(use_true_random=False))
def test_fuzz_toml(rnd):
    _run_one("toml", rnd)


@FUZZ
@given(st.randoms(use_true_random=False))
def test_fuzz_msgpack_envelopes(rnd):
    _run_one("envelope", rnd)


@pytest.fixture(scope="module")
def clean_frame():
    """The clean run's frame 1, computed before the timed examples."""
    return _clean_frame()


@settings(max_examples=60, deadline=3000, derandomize=True, database=None,
          suppress_health_check=[HealthCheck.too_slow])
@given(st.randoms(use_true_random=False))
def test_fuzz_run_driver_payload_messages(clean_frame, rnd):
    """Mutated payload bundles (ps_batch / rm_block items) between ranks."""
    _run_one("run-payload", rnd)


@settings(max_examples=60, deadline=3000, derandomize=True, database=None,
          phases=[Phase.explicit, Phase.reuse, Phase.generate],      # no shrinking of the known failure
          suppress_health_check=[HealthCheck.too_slow])
@given(st.randoms(use_true_random=False))
def test_fuzz_run_driver_control_messages(clean_frame, rnd):
    _run_one("run-control", rnd, allow_known=False)


def _run_with_mutated(kind: str, mutate):
    """Frame 1 of the small run with the `kind` control envelope mutated by
    mutate(obj) (msgpack object, re-packed without the schema check)."""
    from mannavisa.system.run import Run
    from network.host.transport import InprocTransport
    from network.host.wire import decode_envelope

    class T(InprocTransport):
        active = False

        def _m(self, data):
            if self.active and decode_envelope(data).kind == kind:
                obj = msgpack.unpackb(data, raw=False)
                mutate(obj)
                return msgpack.packb(obj, use_bin_type=True)
            return data

        def gather_bytes(self, d, root=0):
            return [self._m(x) for x in super().gather_bytes(d, root)]

        def bcast_bytes(self, d, root=0):
            return self._m(super().bcast_bytes(d, root))

    tp = T()
    r = Run(_run_cfg(), tp)
    r.frames_total = 3
    r.frame(0)
    tp.active = True
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        try:
            r.frame(1)
            outcome = "accepted"
        except Exception as e:             # noqa: BLE001
            outcome = f"{type(e).__name__}: {e}"
    return outcome, [f"{w.category.__name__}: {w.message} ({Path(w.filename).name}:{w.lineno})" for w in caught]


def test_schedule_with_a_huge_arrival_is_refused():
    def nan_arrivals(obj):
        arr = obj["body"]["channels"][0][1]
        arr["data"] = np.full(len(arr["data"]) // 8, np.nan).tobytes()
    outcome, caught = _run_with_mutated("schedule", nan_arrivals)
    assert outcome.startswith("WireError: frame from rank 0") and not caught, (outcome, caught)

    def huge_arrivals(obj):
        arr = obj["body"]["channels"][0][1]
        arr["data"] = np.full(len(arr["data"]) // 8, 1e200).tobytes()
    outcome, caught = _run_with_mutated("schedule", huge_arrivals)
    assert outcome.startswith("WireError: frame from rank 0") and not caught, (outcome, caught)


def test_descriptor_with_a_huge_byte_count_is_refused_quietly():
    def huge_bytes(obj):
        rows = obj["body"]["rows"]
        a = np.frombuffer(rows["data"], "<i8").reshape(rows["shape"]).copy()
        a[:, 3] = 2 ** 62
        rows["data"] = a.tobytes()
    outcome, caught = _run_with_mutated("descriptors", huge_bytes)
    assert outcome.startswith("WireError: frame from rank 0") and not caught, (outcome, caught)
    assert "descriptor" in outcome or "bytes" in outcome, outcome


def test_rejections_through_the_cli_are_one_line(tmp_path):
    """A sample of rejected meshes and configs through `mannavisa render`:
    exit 2, one stderr line naming the file (or the --set)."""
    rng = random.Random(5)
    seen = {"obj": 0, "ply": 0, "toml": 0}
    tries = 0
    while min(seen.values()) < 4 and tries < 400:
        tries += 1
        name = rng.choice(sorted(seen))
        inp = TARGETS[name][0](rng)
        if classify(name, inp) != "rejected":
            continue
        seen[name] += 1
        if name == "toml":
            assert target_toml(inp, cli=True) == "rejected"
            continue
        mesh = tmp_path / f"m{tries}.{name}"
        mesh.write_bytes(inp)
        cfgp = tmp_path / "c.toml"
        cfgp.write_text("[display]\nwidth = 32\nheight = 24\n")
        try:
            _cli_one_line(["render", str(cfgp), "--out", str(tmp_path / f"o{tries}"),
                           "--set", f"scene.mesh={mesh}"], str(mesh))
        except Crash as e:
            pytest.fail(str(e))
    assert min(seen.values()) >= 4, seen


def test_error_lines_stay_short_for_huge_tokens(tmp_path):
    from network.host.wire import MAGIC, SCHEMA_VERSION
    p = tmp_path / "long.obj"
    p.write_text("v 0 0 " + "7" * 50_000 + "x" + "7" * 50_000 + "\n")
    assert target_obj(p.read_bytes()) == "rejected"
    for top in ({"magic": "M" * 100_000}, {"kind": "k" * 100_000}):
        obj = {"magic": MAGIC, "v": SCHEMA_VERSION, "kind": "paramsets", "src": 0,
               "body": {"n": 0, "record_size": 96, "data": b""}}
        obj.update(top)
        assert target_envelope(msgpack.packb(obj, use_bin_type=True)) == "rejected"


def test_ps_batch_without_side_key_is_a_wire_error():
    from network.host.wire import decode_envelope
    data = _recorded_envelopes()["ps_batch"][0]
    obj = msgpack.unpackb(data, raw=False)
    del obj["body"]["side"]
    data = msgpack.packb(obj, use_bin_type=True)
    decode_envelope(data)                      # the wire schema accepts it
    assert target_envelope(data) == "rejected"


def test_array_shape_with_a_zero_and_a_huge_dimension():
    from network.host.wire import pack_array
    for shape in ([0, 2 ** 64 - 1], [2 ** 63, 0], [0, 2 ** 62, 2 ** 62]):
        arr = pack_array(np.zeros((0, 3), np.int64))
        arr["shape"] = shape
        obj = msgpack.unpackb(_recorded_envelopes()["ps_batch"][0], raw=False)
        obj["body"]["batches"] = arr
        assert target_envelope(msgpack.packb(obj, use_bin_type=True)) == "rejected", shape


def _ply_bin(count_value: int, count_type="uint") -> bytes:
    head = ("ply\nformat binary_little_endian 1.0\nelement vertex 3\nproperty float x\nproperty float y\n"
            f"property float z\nelement face 1\nproperty list {count_type} int vertex_indices\nend_header\n").encode()
    return head + struct.pack("<9f", 0, 0, 0, 1, 0, 0, 0, 1, 0) + struct.pack("<I3i", count_value, 0, 1, 2)


@pytest.mark.parametrize("count", [600_000_000, 2 ** 31, 2 ** 32 - 1])
def test_ply_huge_list_count_is_a_mesh_error(count):
    assert target_ply(_ply_bin(1000)) == "rejected"          # control
    assert target_ply(_ply_bin(count)) == "rejected"


def test_ply_error_messages_are_printable():
    data = _ply_bin(1000).replace(b"element face", b"element f\x8fface")
    assert target_ply(data) == "rejected"


def test_ply_signalling_nan_gives_one_line(tmp_path):
    body = _ply_bin(3, "uchar")
    head, rest = body.split(b"end_header\n", 1)
    rest = struct.pack("<I", 0x7F800001) + rest[4:]
    rest = rest[:36] + struct.pack("<B3i", 3, 0, 1, 2)
    p = tmp_path / "snan.ply"
    p.write_bytes(head + b"end_header\n" + rest)
    cfgp = tmp_path / "c.toml"
    cfgp.write_text("[display]\nwidth = 32\nheight = 24\n")
    r = subprocess.run([sys.executable, "-m", "mannavisa.cli", "render", str(cfgp), "--out", str(tmp_path / "o"),
                        "--set", f"scene.mesh={p}"], capture_output=True, text=True, timeout=120, cwd=tmp_path)
    assert r.returncode == 2 and "non-finite vertex coordinate" in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1, r.stderr


# ============================================================ nothing unpickled or evaluated
_BANNED_MODULES = {"pickle", "cPickle", "_pickle", "dill", "cloudpickle", "marshal", "shelve", "joblib",
                   "yaml", "jsonpickle"}
_BANNED_CALLS = {"eval", "exec", "compile", "__import__", "execfile", "input"}
#: mpi4py's lower-case methods pickle their payloads
_MPI_PICKLING = {"send", "recv", "isend", "irecv", "bcast", "gather", "allgather", "scatter", "alltoall",
                 "sendrecv", "reduce", "allreduce", "bsend", "ssend", "issend", "mprobe", "improbe"}


def _sources():
    for pkg in PACKAGES:
        for p in sorted((ROOT / pkg).rglob("*.py")):
            yield p, ast.parse(p.read_text(), str(p))


def test_nothing_is_unpickled_or_evaluated():
    found = []
    n_files = 0
    for p, tree in _sources():
        n_files += 1
        rel = p.relative_to(ROOT)
        for node in ast.walk(tree):
            if isinstance(node, ast.Import):
                found += [f"{rel}:{node.lineno}: import {a.name}" for a in node.names
                          if a.name.split(".")[0] in _BANNED_MODULES]
            elif isinstance(node, ast.ImportFrom) and node.module and node.module.split(".")[0] in _BANNED_MODULES:
                found.append(f"{rel}:{node.lineno}: from {node.module} import ...")
            elif isinstance(node, ast.Call):
                fn = node.func
                name = fn.id if isinstance(fn, ast.Name) else fn.attr if isinstance(fn, ast.Attribute) else None
                if isinstance(fn, ast.Name) and name in _BANNED_CALLS:
                    found.append(f"{rel}:{node.lineno}: {name}(...)")
                if name in ("load", "loads") and isinstance(fn, ast.Attribute) and \
                        getattr(fn.value, "id", "") in ("np", "numpy", "pickle", "torch", "yaml"):
                    found.append(f"{rel}:{node.lineno}: {fn.value.id}.{name}(...)")
                if isinstance(fn, ast.Attribute) and name in _MPI_PICKLING and \
                        isinstance(fn.value, (ast.Attribute, ast.Name)) and \
                        "comm" in ast.unparse(fn.value).lower():
                    found.append(f"{rel}:{node.lineno}: {ast.unparse(fn)} (mpi4py pickles)")
                for kw in node.keywords:
                    if kw.arg in ("allow_pickle", "object_hook", "object_pairs_hook", "list_hook") or \
                            (kw.arg == "shell" and getattr(kw.value, "value", False) is True):
                        found.append(f"{rel}:{node.lineno}: {ast.unparse(fn)}(..., {kw.arg}=...)")
    assert n_files > 40
    assert not found, "\n".join(found)


def test_every_msgpack_decode_goes_through_wire_with_limits():
    """Only network/host/wire.py decodes msgpack; its one decoder of foreign
    data sets every size limit; the other unpackb re-reads its own
    encoding."""
    uses = []
    for p, tree in _sources():
        for node in ast.walk(tree):
            if isinstance(node, ast.Call) and isinstance(node.func, ast.Attribute) and \
                    node.func.attr in ("unpackb", "Unpacker", "unpack") and \
                    getattr(node.func.value, "id", "") == "msgpack":
                fn = next((f.name for f in ast.walk(tree) if isinstance(f, (ast.FunctionDef,))
                           and f.lineno <= node.lineno <= f.end_lineno), "?")
                uses.append((str(p.relative_to(ROOT)), node.func.attr, fn,
                             {kw.arg for kw in node.keywords}))
    assert {(f, a, fn) for f, a, fn, _ in uses} == {("network/host/wire.py", "Unpacker", "_decode"),
                                                   ("network/host/wire.py", "unpackb", "encode_envelope")}, \
        uses
    kws = next(k for _, a, _, k in uses if a == "Unpacker")
    assert {"max_buffer_size", "max_bin_len", "max_str_len", "max_array_len", "max_map_len",
            "max_ext_len", "ext_hook"} <= kws


def test_unpacker_limits_in_effect(monkeypatch):
    """At run time: every limit is at most the envelope's own length (no
    declared length can make the decoder allocate more than it got)."""
    from network.host import wire
    seen = []
    real = msgpack.Unpacker

    def spy(*a, **kw):
        seen.append(kw)
        return real(*a, **kw)

    monkeypatch.setattr(wire.msgpack, "Unpacker", spy)
    envs = _valid_envelopes(random.Random(1))
    assert len(envs) >= 8
    for kind, data in envs.items():
        wire.decode_envelope(data, sender_name="rank 1")
        kw = seen[-1]
        n = len(data)
        for k in ("max_bin_len", "max_str_len", "max_array_len", "max_map_len"):
            assert 0 < kw[k] <= n, (kind, k, kw[k], n)
        assert kw["max_ext_len"] == 0 and kw["max_buffer_size"] <= wire.MAX_ENVELOPE_BYTES
    # an envelope declaring a 4 GiB bin, a 2^32-entry array or map: refused at once
    for head in (b"\xc6\xff\xff\xff\xff", b"\xdd\xff\xff\xff\xff", b"\xdf\xff\xff\xff\xff"):
        assert target_envelope(b"\x85\xa5magic" + head + b"\0" * 64) == "rejected"


# ============================================================ accepted but unsafe to render
def _safe_for_the_kernel(fields, side, height, rm_size):
    """What visa/fast/kernel.render_batch needs of a parameter set to stay in
    its arrays: scanlines inside the display, RM slots inside the 8 RM
    memories, phong with its side data, a mode it renders."""
    ctrl = fields["ctrl"]
    mode = ctrl & ps_MODE_MASK()
    rows_ok = (fields["y0"] + fields["n1"] + fields["n2"] <= height).all()
    rmi = (ctrl >> 3) & 7
    col = (ctrl >> 10) & 1
    rm_ok = (rmi + 2 * col <= 7).all()
    phong_ok = not (mode == 2).any() or side is not None
    return rows_ok, rm_ok, phong_ok


def ps_MODE_MASK():
    from visa import paramset as ps
    return ps.MODE_MASK


def _payload_with(**changes):
    from manna.setup import setup
    from mannavisa.system import protocol as proto
    from visa import paramset as ps
    win = np.zeros((1, 3, 4))
    win[0, :, :2] = [[2, 2], [2, 10], [10, 2]]
    win[0, :, 2] = 0.5
    win[0, :, 3] = 1.0
    packed, _, _ = setup(win, np.full((1, 3, 3), 0.5), width=32, height=24, mode="gouraud",
                         hue_deg=0.0, saturation=1.0)
    f = ps.unpack(packed)
    for k, v in changes.items():
        f[k][:] = v
    return proto.encode_psets(0, 0, 0, 0, ps.pack(f), "default")


_VISA_CHILD = r"""
import sys
import numpy as np
from mannavisa.system import protocol as proto
from mannavisa.config import load_config
from visa.renderer import FastVisa
data = sys.stdin.buffer.read()
kind, body = proto.decode_payload(data, "manna node 0 (rank 1)", 45, "default")
cfg = load_config(None, ["display.width=32", "display.height=24", "visa.rm_size=45", "visa.shading=gouraud"])
vr = FastVisa(cfg)
vr.begin_frame()
vr.render(None, body["side"], fields=body["fields"])
st = vr.end_frame()
print("rendered", "pixels_written", st["pixels_written"])
"""


def _decode_and_render_in_a_child(data: bytes):
    r = subprocess.run([sys.executable, "-c", _VISA_CHILD], input=data, capture_output=True, timeout=120,
                       cwd=ROOT)
    r.stdout, r.stderr = r.stdout.decode(errors="replace"), r.stderr.decode(errors="replace")
    return r


def test_scanlines_below_the_display_are_scissored():
    """A checksum-valid set whose scanlines run far below the display
    (y0=23, n1=60000, zero slopes, xl=2, xr=10 px on a 32x24 display)
    passes decode_payload; the kernel must scissor the rows (it once wrote
    z-memory, FCM and colour out of bounds: SIGSEGV).  In a child process,
    so a crash cannot take the test run with it."""
    data = _payload_with(y0=23, n1=60000, n2=0, dxlu=0, dxru=0, xl=2 << 16, xr=10 << 16)
    r = _decode_and_render_in_a_child(data)
    assert r.returncode == 0 and "rendered" in r.stdout, \
        f"exit {r.returncode}, stdout {r.stdout!r}, stderr {r.stderr[-300:]!r}"
    assert "pixels_written 8" in r.stdout, r.stdout       # row 23 only: pixels 2..9


def test_protocol_refuses_phong_sets_without_side_data():
    from mannavisa.system import protocol as proto
    from network.errors import WireError
    from visa import paramset as ps
    from visa.shading import MODE_PHONG
    data = _payload_with(ctrl=(MODE_PHONG | ps.ZTEST_BIT | ps.ZWRITE_BIT | ps.RGBWRITE_BIT))
    with pytest.raises(WireError, match="manna node 0"):
        proto.decode_payload(data, "manna node 0 (rank 1)", 45, "default")


def test_out_of_range_rm_addresses_stay_inside_the_tables():
    """Coloured light with RM index 7 (R, G, B would be memories 7, 8, 9)
    and RM entries of 65535 (> RM_ONE = 4095): accepted by the protocol,
    the kernel keeps both inside its tables (index 5, entries saturated to
    12 bits): the same image as index 5 with entries of 4095."""
    code = r"""
import sys, numpy as np
sys.path.insert(0, "tests")
import test_fuzz_inputs as F
from mannavisa.system import protocol as proto
from mannavisa.config import load_config
from visa import paramset as ps
from visa.renderer import FastVisa
from manna.setup import setup
cfg = load_config(None, ["display.width=32", "display.height=24", "visa.rm_size=45"])
win = np.zeros((1, 3, 4)); win[0, :, :2] = [[2, 2], [2, 20], [28, 2]]; win[0, :, 2] = 0.5; win[0, :, 3] = 1
imgs = []
for rmi, val in ((7, 65535), (5, 4095)):
    packed, _, _ = setup(win, np.tile([0.2, 0.3, 0.9], (1, 3, 1)), width=32, height=24,
                         mode="reflectance-map", hue_deg=0.0, saturation=1.0, rm_index=rmi % 8, coloured=True)
    maps = np.full((3, 45, 45), val, np.uint16)
    kind, body = proto.decode_payload(proto.encode_psets(0, 0, 0, 0, packed, "default"), "m", 45, "default")
    k2, rmb = proto.decode_payload(proto.encode_rm(0, 0, 0, 1, maps), "m", 45, "default")
    vr = FastVisa(cfg)
    vr.load_rm(5, rmb["maps"])
    vr.begin_frame(); vr.render(None, fields=body["fields"]); vr.end_frame()
    imgs.append(vr.image())
print("same" if np.array_equal(*imgs) and imgs[0].any() else "different")
"""
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120, cwd=ROOT)
    assert r.returncode == 0 and r.stdout.strip() == "same", (r.returncode, r.stdout, r.stderr[-400:])


def test_every_setup_output_is_safe_for_the_kernel():
    """Control: what the emulator itself sends always meets the kernel's
    preconditions (the gaps above are reachable only from a bad sender)."""
    from manna.setup import setup
    rng = np.random.default_rng(0)
    win = np.zeros((400, 3, 4))
    win[:, :, :2] = rng.uniform(-50, 80, (400, 3, 2))
    win[:, :, 2] = rng.uniform(0, 1, (400, 3))
    win[:, :, 3] = 1
    from visa import paramset as ps
    packed, _, _ = setup(win[:, ::-1], np.tile([0, 0, 1.0], (400, 3, 1)), width=32, height=24,
                         mode="reflectance-map", hue_deg=0, saturation=1, rm_index=5, coloured=True)
    assert len(packed) > 50
    assert all(_safe_for_the_kernel(ps.unpack(packed), None, 24, 45))
