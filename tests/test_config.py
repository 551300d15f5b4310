"""Tests for mannavisa.config: defaults, overrides, errors, dump round trip."""
from __future__ import annotations

import math

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from mannavisa.config import (
    SCHEMA, SHADINGS, config_from_dict, config_from_text, dump_config, load_config, schema_help,
)
from mannavisa.errors import ConfigError, UserError


def write(tmp_path, text, name="x.toml"):
    p = tmp_path / name
    p.write_text(text)
    return p


def err(fn, *args, **kw) -> str:
    with pytest.raises(ConfigError) as ei:
        fn(*args, **kw)
    msg = str(ei.value)
    assert "\n" not in msg and "\r" not in msg
    return msg


# --- defaults ------------------------------------------------------------------

def test_defaults():
    c = load_config(None)
    assert c["scene"]["mesh"] == "sphere"
    assert c["scene"]["hue"] == 30.0 and c["scene"]["saturation"] == 0.8
    assert c["scene"]["transform"] is None
    assert c["scene"]["material"] == {"ka": 0.1, "kd": 0.7, "ks": 0.5, "shininess": 32.0}
    assert c["scene"]["lights"] == [{"direction": [1.0, 1.0, 1.0], "color": [1.0, 1.0, 1.0]}]
    # the schema's camera, as given (camera.fit = "off")
    assert load_config(None, ["camera.fit=off"])["camera"] == {
        "fit": "off", "eye": [0.0, 0.0, 3.0], "target": [0.0, 0.0, 0.0],
        "up": [0.0, 1.0, 0.0], "fov_y": 45.0, "near": 0.1, "far": 100.0,
        "keys": []}
    # no camera.eye: camera.fit = "auto" frames the unit sphere along -z, and
    # the resolved config holds the camera it chose (fit "off")
    cam = c["camera"]
    assert cam["fit"] == "off" and cam["target"] == [0.0, 0.0, 0.0] and cam["up"] == [0.0, 1.0, 0.0]
    assert cam["eye"][:2] == [0.0, 0.0] and 2.5 < cam["eye"][2] < 3.0
    assert 0.5 < cam["near"] < cam["eye"][2] - 1.0 and cam["far"] > cam["eye"][2] + 1.0
    assert c["stereo"]["convergence"] == cam["eye"][2]
    assert c["stereo"]["eye_separation"] == pytest.approx(0.1 * cam["eye"][2] / 3.0)
    assert c["scene"]["objects"] == []
    assert (c["display"]["width"], c["display"]["height"]) == (1280, 1024)
    assert c["visa"]["shading"] == "reflectance-map" and c["visa"]["rm_size"] == 180
    assert c["visa"]["local_viewer"] is True and c["visa"]["atan_bits"] == 10
    assert c["system"]["output"] == "mono" and c["system"]["channels"] == 1
    assert c["system"]["manna_nodes"] == 8 and c["system"]["batch_size"] == 64
    assert load_config(None, ["camera.fit=off"])["stereo"] == {"eye_separation": 0.1, "convergence": 3.0}
    assert c["look_around"] == {"fov_x_deg": 0.0}
    assert c["manna"]["clock_hz"] == 50e6 and c["manna"]["cpus_per_node"] == 2
    # every schema key appears, nested by its dotted path
    for path in SCHEMA:
        node = c
        for part in path.split("."):
            node = node[part]


def test_defaults_are_fresh_copies():
    a = load_config(None)
    a["camera"]["eye"][0] = 99.0
    a["scene"]["lights"].clear()
    b = load_config(None)
    assert b["camera"]["eye"][0] == 0.0 and len(b["scene"]["lights"]) == 1


def test_empty_file_and_dict_equal_defaults(tmp_path):
    d = load_config(None)
    assert load_config(write(tmp_path, "")) == d
    assert config_from_dict({}) == d
    assert config_from_dict({"camera": {}, "scene": {"material": {}}}) == d


def test_schema_help_lists_every_key():
    text = schema_help()
    for path in SCHEMA:
        assert path in text


# --- file + overrides ------------------------------------------------------------

def test_file_values_and_types(tmp_path):
    p = write(tmp_path, """
[scene]
hue = 400
[scene.material]
ks = 0
[camera]
fov_y = 60        # int accepted, becomes float
eye = [1, 2, 3]
[display]
width = 640
[visa]
shading = "phong"
local_viewer = false
""")
    c = load_config(p)
    assert c["scene"]["hue"] == 40.0
    assert c["scene"]["material"]["ks"] == 0.0 and isinstance(c["scene"]["material"]["ks"], float)
    assert c["camera"]["fov_y"] == 60.0 and isinstance(c["camera"]["fov_y"], float)
    assert c["camera"]["eye"] == [1.0, 2.0, 3.0]
    assert all(isinstance(x, float) for x in c["camera"]["eye"])
    assert c["display"]["width"] == 640 and c["display"]["height"] == 1024
    assert c["visa"]["shading"] == "phong" and c["visa"]["local_viewer"] is False


def test_overrides_beat_file(tmp_path):
    p = write(tmp_path, '[display]\nwidth = 640\n[visa]\nshading = "phong"\n')
    c = load_config(p, ["display.width=800", "visa.shading=gouraud", "camera.eye=[0,0,5]",
                        "visa.local_viewer=false", "scene.material.ks=0.2"])
    assert c["display"]["width"] == 800
    assert c["visa"]["shading"] == "gouraud"
    assert c["camera"]["eye"] == [0.0, 0.0, 5.0]
    assert c["visa"]["local_viewer"] is False
    assert c["scene"]["material"]["ks"] == 0.2
    # later override wins
    assert load_config(p, ["display.width=1", "display.width=2"])["display"]["width"] == 2
    # overrides apply to defaults too
    assert load_config(None, ["display.height=480"])["display"]["height"] == 480


def test_override_bare_and_quoted_strings():
    assert load_config(None, ["visa.shading=phong"])["visa"]["shading"] == "phong"
    assert load_config(None, ['visa.shading="fast-phong"'])["visa"]["shading"] == "fast-phong"
    assert load_config(None, [" visa.shading = dirty-phong "])["visa"]["shading"] == "dirty-phong"


def test_override_lights_inline():
    c = load_config(None, ["scene.lights=[{direction=[0,0,1]}, {direction=[1,0,0], color=[0.5,0,0]}]"])
    assert c["scene"]["lights"] == [{"direction": [0.0, 0.0, 1.0], "color": [1.0, 1.0, 1.0]},
                                    {"direction": [1.0, 0.0, 0.0], "color": [0.5, 0.0, 0.0]}]
    assert load_config(None, ["scene.lights=[]"])["scene"]["lights"] == []


# --- errors: file-level ----------------------------------------------------------

def test_missing_file(tmp_path):
    p = tmp_path / "nope.toml"
    assert err(load_config, p) == f"{p}: no such file"


def test_directory_is_not_a_file(tmp_path):
    assert err(load_config, tmp_path).startswith(f"{tmp_path}: ")


def test_not_utf8(tmp_path):
    p = tmp_path / "x.toml"
    p.write_bytes(b"[camera]\nfov_y = 1 # \xff\n")
    assert err(load_config, p).startswith(f"{p}: not UTF-8")


def test_toml_syntax_error_names_line():
    msg = err(config_from_text, "[camera]\n\nfov_y = = 3\n", "configs/x.toml")
    assert msg.startswith("configs/x.toml: TOML syntax error: ")
    assert "(at line 3, column 9)" in msg


def test_unknown_key_with_suggestion():
    msg = err(config_from_text, "[camera]\nfovy = 30\n", "configs/x.toml")
    assert msg.startswith("configs/x.toml: unknown key 'camera.fovy'")
    assert "did you mean 'camera.fov_y'?" in msg


def test_unknown_section_and_nested_key():
    assert "unknown key 'camra'" in err(config_from_text, "[camra]\neye=[0,0,1]\n", "f.toml")
    msg = err(config_from_text, "[scene.material]\nkss = 0.1\n", "f.toml")
    assert "unknown key 'scene.material.kss'" in msg and "'scene.material.ks'" in msg
    assert "unknown key 'bogus'" in err(config_from_text, "bogus = 1\n", "f.toml")


@pytest.mark.parametrize("key,hint", [
    ("stereo.foo", None),                       # no key of [stereo] is like it: no suggestion
    ("stereo.convergance", "stereo.convergence"),
    ("camera.fovy", "camera.fov_y"),
    ("scene.material.kss", "scene.material.ks"),
    ("camra.eye", "camera.eye"),                # a misspelt section: the key meant
    ("camra.foo", None),
])
def test_unknown_key_suggests_a_key_of_its_own_section(key, hint):
    msg = err(load_config, None, [f"{key}=1"])
    expect = f"--set {key}=1: unknown key '{key}'"
    assert msg == (expect + (f"; did you mean '{hint}'?" if hint else ""))
    sec, _, leaf = key.rpartition(".")
    if sec != "camra":         # a file names the unknown section itself (test_unknown_section_and_nested_key)
        text = err(config_from_text, f"[{sec}]\n{leaf} = 1\n", "f.toml")
        assert text == f"f.toml: unknown key '{key}'" + (f"; did you mean '{hint}'?" if hint else "")


def test_section_must_be_table():
    assert err(config_from_text, "camera = 3\n", "f.toml") == \
        "f.toml: camera: expected a table, got integer 3"


@pytest.mark.parametrize("toml, expect", [
    ('[camera]\nfov_y = "abc"', "configs/x.toml: camera.fov_y: expected a number, got string 'abc'"),
    ("[visa]\nrm_size = 20", "configs/x.toml: visa.rm_size: must be between 45 and 720, got 20"),
    ("[camera]\nfov_y = true", "configs/x.toml: camera.fov_y: expected a number, got boolean true"),
    ("[camera]\nfov_y = 180", "configs/x.toml: camera.fov_y: must be strictly between 0 and 180, got 180.0"),
    ("[camera]\nfov_y = nan", "configs/x.toml: camera.fov_y: must be a finite number, got float nan"),
    ("[camera]\nnear = -inf", "configs/x.toml: camera.near: must be a finite number, got float -inf"),
    ("[camera]\nnear = 0", "configs/x.toml: camera.near: must be > 0, got 0.0"),
    ("[display]\nwidth = 640.0", "configs/x.toml: display.width: expected an integer, got float 640.0"),
    ("[display]\nwidth = true", "configs/x.toml: display.width: expected an integer, got boolean true"),
    ("[display]\nheight = 8193", "configs/x.toml: display.height: must be between 1 and 8192, got 8193"),
    ("[visa]\nlocal_viewer = 1", "configs/x.toml: visa.local_viewer: expected true or false, got integer 1"),
    ("[visa]\natan_bits = 3", "configs/x.toml: visa.atan_bits: must be between 4 and 16, got 3"),
    ("[scene]\nsaturation = 1.5", "configs/x.toml: scene.saturation: must be between 0 and 1, got 1.5"),
    ("[scene]\nmesh = 3", "configs/x.toml: scene.mesh: expected a string, got integer 3"),
    ("[system]\nmanna_nodes = 0", "configs/x.toml: system.manna_nodes: must be between 1 and 1024, got 0"),
    ("[manna]\ncpus_per_node = 3", "configs/x.toml: manna.cpus_per_node: must be between 1 and 2, got 3"),
    ("[look_around]\nfov_x_deg = 180", "configs/x.toml: look_around.fov_x_deg: must be >= 0 and < 180, got 180.0"),
])
def test_value_errors(toml, expect):
    assert err(config_from_text, toml, "configs/x.toml") == expect


def test_enum_error_suggests():
    msg = err(config_from_text, '[visa]\nshading = "phonk"', "configs/x.toml")
    assert msg.startswith("configs/x.toml: visa.shading: must be one of reflectance-map, phong,")
    assert "did you mean 'phong'?" in msg
    msg = err(config_from_text, '[system]\ntopology = "ring"', "configs/x.toml")
    assert msg.startswith("configs/x.toml: system.topology: must be one of auto, single, clustered")


def test_mesh_name_errors(tmp_path, monkeypatch):
    msg = err(config_from_text, '[scene]\nmesh = "sphare"', "f.toml")
    assert msg.startswith("f.toml: scene.mesh: must be one of sphere, torus, spheres or a .obj/.ply path")
    assert "did you mean 'sphere'?" in msg
    monkeypatch.chdir(tmp_path)
    (tmp_path / "models").mkdir()
    # one triangle each: a mesh with none is an input error (tests/test_cli_errors.py)
    (tmp_path / "models/bunny.obj").write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n")
    (tmp_path / "x.PLY").write_text("ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\n"
                                    "property float y\nproperty float z\nelement face 1\n"
                                    "property list uchar int vertex_indices\nend_header\n"
                                    "0 0 0\n1 0 0\n0 1 0\n3 0 1 2\n")
    for ok in ("torus", "spheres", "models/bunny.obj", "x.PLY"):
        assert config_from_dict({"scene": {"mesh": ok}})["scene"]["mesh"] == ok


def test_huge_int_is_not_finite():
    msg = err(config_from_dict, {"camera": {"near": 10 ** 400}}, "d")
    assert msg.startswith("d: camera.near: must be a finite number, got integer")


# --- errors: overrides -----------------------------------------------------------

def test_override_unknown_key():
    msg = err(load_config, None, ["camera.fov=1"])
    assert msg.startswith("--set camera.fov=1: unknown key 'camera.fov'")


@pytest.mark.parametrize("arg", ["foo", "camera.fov_y", "=3", "camera=3", ".x=1", "camera.=1"])
def test_override_malformed(arg):
    assert err(load_config, None, [arg]) == f"--set {arg}: expected section.key=value"


def test_override_value_errors_name_the_override(tmp_path):
    p = write(tmp_path, "[camera]\nfov_y = 30\n")
    assert err(load_config, p, ["camera.fov_y=abc"]) == \
        "--set camera.fov_y=abc: camera.fov_y: expected a number, got string 'abc'"
    assert err(load_config, p, ["visa.rm_size=20"]) == \
        "--set visa.rm_size=20: visa.rm_size: must be between 45 and 720, got 20"
    assert err(load_config, p, ["camera.eye=[0,0]"]) == \
        "--set camera.eye=[0,0]: camera.eye: expected an array of 3 finite numbers, got array [0, 0]"
    # a file error is reported before overrides are looked at
    q = write(tmp_path, "[camera]\nfovy = 30\n", "y.toml")
    assert err(load_config, q, ["camera.fov_y=abc"]).startswith(f"{q}: unknown key 'camera.fovy'")


def test_override_cannot_inject_keys():
    # a multi-line value is not parsed as TOML document; it stays a string
    assert "expected a number" in err(load_config, None, ["camera.fov_y=1\nnear = 2"])


# --- vectors and matrices ----------------------------------------------------------

@pytest.mark.parametrize("value", ["[0, 0]", "[0, 0, 0, 0]", "3", '"abc"', '[0, "a", 0]',
                                   "[0, true, 0]", "[0, nan, 0]", "[[0], [0], [0]]"])
def test_vec3_errors(value):
    msg = err(config_from_text, f"[camera]\ntarget = {value}", "f.toml")
    assert msg.startswith("f.toml: camera.target: expected an array of 3 finite numbers, got ")


def test_vector_component_constraints():
    assert err(config_from_text, "[display]\nbackground = [0, 2, 0]", "f.toml") == \
        "f.toml: display.background: each component must be between 0 and 1, got [0.0, 2.0, 0.0]"
    assert err(config_from_text, "[camera]\nup = [0, 0, 0]", "f.toml") == \
        "f.toml: camera.up: must not be the zero vector, got [0.0, 0.0, 0.0]"


def test_transform_matrix():
    rows = [[1, 0, 0, 2], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]]
    c = config_from_dict({"scene": {"transform": rows}})
    assert c["scene"]["transform"] == [[float(x) for x in r] for r in rows]
    flat = [x for r in rows for x in r]
    assert config_from_dict({"scene": {"transform": flat}})["scene"]["transform"] == c["scene"]["transform"]
    for bad in ([[1, 0, 0], [0, 1, 0], [0, 0, 1]], rows[:3], [[1, 0, 0, "x"]] + rows[1:], [1.0] * 15):
        msg = err(config_from_dict, {"scene": {"transform": bad}}, "d")
        assert msg.startswith("d: scene.transform: expected a 4x4 matrix")


# --- lights ------------------------------------------------------------------------

def test_lights_list(tmp_path):
    p = write(tmp_path, """
[[scene.lights]]
direction = [0, 0, 1]
[[scene.lights]]
direction = [1, 0, 0]
color = [0.5, 0.25, 2]
""")
    c = load_config(p)
    assert c["scene"]["lights"] == [
        {"direction": [0.0, 0.0, 1.0], "color": [1.0, 1.0, 1.0]},
        {"direction": [1.0, 0.0, 0.0], "color": [0.5, 0.25, 2.0]},
    ]


def test_no_lights_allowed():
    assert config_from_text("[scene]\nlights = []\n")["scene"]["lights"] == []


def test_light_errors():
    src = "f.toml"
    assert err(config_from_text, "[[scene.lights]]\ncolor = [1, 1, 1]\n", src) == \
        "f.toml: scene.lights[0]: missing required key 'direction'"
    assert err(config_from_text, "[[scene.lights]]\ndirection = [1, 0, 0]\n"
               "[[scene.lights]]\ndirection = [0, 0, 0]\n", src) == \
        "f.toml: scene.lights[1].direction: must not be the zero vector, got [0.0, 0.0, 0.0]"
    assert err(config_from_text, "[[scene.lights]]\ndirection = [1, 0, 0]\ncolor = [1, -1, 1]\n", src) == \
        "f.toml: scene.lights[0].color: each component must be >= 0, got [1.0, -1.0, 1.0]"
    msg = err(config_from_text, "[[scene.lights]]\ndirection = [1, 0, 0]\ncolour = [1, 1, 1]\n", src)
    assert msg.startswith("f.toml: unknown key 'scene.lights[0].colour'") and "'color'" in msg
    assert err(config_from_text, "[scene.lights]\ndirection = [1, 0, 0]\n", src).startswith(
        "f.toml: scene.lights: expected an array of tables")
    assert err(config_from_text, "[scene]\nlights = [1]\n", src) == \
        "f.toml: scene.lights[0]: expected a table, got integer 1"
    nine = "".join("[[scene.lights]]\ndirection = [1, 0, 0]\n" for _ in range(9))
    assert err(config_from_text, nine, src) == "f.toml: scene.lights: at most 8 entries allowed, got 9"
    eight = "".join("[[scene.lights]]\ndirection = [1, 0, 0]\n" for _ in range(8))
    assert len(config_from_text(eight)["scene"]["lights"]) == 8


# --- cross-key checks ----------------------------------------------------------------

def test_far_must_exceed_near():
    assert err(config_from_text, "[camera]\nnear = 5\nfar = 5\n", "f.toml") == \
        "f.toml: camera.far: must be greater than camera.near (5.0), got 5.0"
    msg = err(load_config, None, ["camera.near=200"])
    assert msg.startswith("--set camera.near=200: camera.far: must be greater than camera.near")


def test_eye_must_differ_from_target():
    msg = err(config_from_text, "[camera]\neye = [1, 2, 3]\ntarget = [1, 2, 3]\n", "f.toml")
    assert msg.startswith("f.toml: camera.eye and camera.target must differ")


def test_up_not_parallel_to_view():
    msg = err(config_from_text, "[camera]\nup = [0, 0, -2]\n", "f.toml")
    assert msg.startswith("f.toml: camera.up: must not be parallel to the view direction")
    msg = err(load_config, None, ["camera.eye=[0,5,0]"])
    assert msg.startswith("--set camera.eye=[0,5,0]: camera.up: must not be parallel")


@pytest.mark.parametrize("output, channels", [("mono", 1), ("stereo", 2), ("look-around", 4)])
def test_channels_derived_from_output(output, channels):
    c = load_config(None, [f"system.output={output}"])
    assert c["system"]["channels"] == channels


@pytest.mark.parametrize("output, channels", [("mono", 1), ("stereo", 2), ("look-around", 2),
                                              ("look-around", 3), ("look-around", 4)])
def test_channels_consistent(output, channels):
    c = config_from_dict({"system": {"output": output, "channels": channels}})
    assert c["system"]["channels"] == channels


@pytest.mark.parametrize("output, channels, need", [("mono", 2, "1 channel"), ("stereo", 1, "2 channels"),
                                                    ("stereo", 4, "2 channels"),
                                                    ("look-around", 1, "2..4 channels")])
def test_channels_inconsistent(output, channels, need):
    msg = err(config_from_text, f'[system]\noutput = "{output}"\nchannels = {channels}\n', "f.toml")
    assert msg == f"f.toml: system.channels: output '{output}' needs {need}, got {channels}"


def test_channels_error_names_override():
    msg = err(load_config, None, ["system.output=stereo", "system.channels=3"])
    assert msg.startswith("--set system.channels=3: system.channels:")


# --- paths ---------------------------------------------------------------------------

def test_mesh_path_resolution(tmp_path, monkeypatch):
    cfgdir = tmp_path / "configs"
    cfgdir.mkdir()
    (cfgdir / "here.obj").write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n")
    (tmp_path / "cwd.obj").write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n")
    monkeypatch.chdir(tmp_path)
    p = cfgdir / "x.toml"
    for mesh, expect in [("here.obj", str(cfgdir / "here.obj")),  # next to the config file
                         ("cwd.obj", "cwd.obj"),                  # else relative to CWD
                         ("sphere", "sphere")]:
        p.write_text(f'[scene]\nmesh = "{mesh}"\n')
        assert load_config(p)["scene"]["mesh"] == expect
    # a mesh file in neither place: the key and both places are named
    p.write_text('[scene]\nmesh = "missing.ply"\n')
    assert err(load_config, p) == (f"{p}: scene.mesh: no mesh file 'missing.ply' (looked in "
                                   f"{cfgdir.resolve()}/ and {tmp_path.resolve()}/ (the current directory))")
    assert err(load_config, p, ["scene.mesh=spot.obj"]) == (
        f"--set scene.mesh=spot.obj: scene.mesh: no mesh file 'spot.obj' (looked in "
        f"{tmp_path.resolve()}/ (the current directory) and {cfgdir.resolve()}/)")
    rel = load_config("configs/x.toml", ["scene.mesh=here.obj"])["scene"]["mesh"]
    assert rel == str(cfgdir.relative_to(tmp_path) / "here.obj")


# --- dump round trip -------------------------------------------------------------------

def test_dump_round_trip_defaults(tmp_path):
    c = load_config(None)
    text = dump_config(c)
    assert "\ntransform" not in text  # None is left out
    p = write(tmp_path, text, "dump.toml")
    assert load_config(p) == c


def test_dump_round_trip_full(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    (tmp_path / 'we"ird\\name.obj').write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n")
    c = load_config(None, [
        "scene.transform=[[1,0,0,0],[0,0,-1,0],[0,1,0,0],[0,0,0,1]]",
        "scene.lights=[{direction=[0,0,1], color=[0.1,0.2,0.3]}, {direction=[1,2,3]}]",
        'scene.mesh=we"ird\\name.obj', "system.output=look-around", "system.channels=3",
        "visa.t_pixel=1e-300", "camera.fov_y=33.333333333333336", "scene.hue=-0.0000001",
    ])
    assert c["scene"]["mesh"] == 'we"ird\\name.obj'
    text = dump_config(c)
    assert load_config(write(tmp_path, text, "dump.toml")) == c
    assert dump_config(config_from_text(text)) == text


def test_dump_round_trip_no_lights():
    c = load_config(None, ["scene.lights=[]"])
    assert config_from_text(dump_config(c)) == c


finite = st.floats(allow_nan=False, allow_infinity=False, width=64)
unit = st.floats(0, 1)
vec = st.lists(st.floats(-1e6, 1e6), min_size=3, max_size=3)


@settings(max_examples=100, deadline=None)
@given(hue=finite, ks=unit, bg=st.lists(unit, min_size=3, max_size=3), eye=vec,
       width=st.integers(1, 8192), shading=st.sampled_from(SHADINGS),
       lights=st.lists(st.fixed_dictionaries({"direction": vec.filter(lambda v: any(v)),
                                              "color": st.lists(st.floats(0, 10), min_size=3, max_size=3)}),
                       max_size=8))
def test_dump_round_trip_random(hue, ks, bg, eye, width, shading, lights):
    d = {"scene": {"hue": hue, "material": {"ks": ks}, "lights": lights},
         "display": {"background": bg, "width": width}, "visa": {"shading": shading},
         "camera": {"eye": eye, "target": [e + 1.0 for e in eye], "up": [0.0, 1.0, 0.0]}}
    try:
        c = config_from_dict(d)
    except ConfigError:
        return  # e.g. eye + 1 rounds back to eye
    assert 0.0 <= c["scene"]["hue"] < 360.0
    assert config_from_text(dump_config(c)) == c


# --- robustness: garbage only ever raises ConfigError ------------------------------

_keys = st.sampled_from([p.rsplit(".", 1)[-1] for p in SCHEMA] + ["fovy", "x", '"a.b"', "direction"])
_headers = st.sampled_from(sorted({p.rsplit(".", 1)[0] for p in SCHEMA}) + ["scene.lights", "nope"])
_values = st.one_of(
    st.integers(-10 ** 30, 10 ** 30).map(str), finite.map(repr), st.sampled_from(
        ["true", "false", "nan", "inf", "-inf", '"phong"', '"sphere"', "[0,0,0]", "[1,1,1]", "[]",
         "[0, 1]", "{}", "1979-05-27", "[[1,0,0,0],[0,1,0,0],[0,0,1,0],[0,0,0,1]]", '"', "[", "= ="]),
    st.text(max_size=8).map(repr),
)
_line = st.one_of(
    st.tuples(_keys, _values).map(lambda kv: f"{kv[0]} = {kv[1]}"),
    _headers.map(lambda h: f"[{h}]"), _headers.map(lambda h: f"[[{h}]]"),
    st.text(max_size=20),
)
_toml_ish = st.one_of(st.text(max_size=200), st.lists(_line, max_size=12).map("\n".join))


@settings(max_examples=200, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(text=_toml_ish, overrides=st.lists(st.one_of(
    st.text(max_size=30), st.tuples(st.sampled_from(list(SCHEMA)), _values).map("=".join)), max_size=3))
def test_garbage_only_raises_config_error(text, overrides):
    try:
        c = config_from_text(text, "g.toml", overrides)
    except ConfigError as e:
        msg = str(e)
        assert isinstance(e, UserError)
        assert msg.startswith(("g.toml: ", "--set ")) and msg.isprintable()
        return
    # anything accepted is valid and dumps back to itself
    assert isinstance(c["camera"]["fov_y"], float) and math.isfinite(c["camera"]["fov_y"])
    assert config_from_text(dump_config(c)) == c
