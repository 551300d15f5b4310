"""Checkpoints and --resume on the runs that stress them (issue 27):
a 2-bit frame counter that wraps within a 6-frame run (FC 0, 1, 2, 3,
0, 1: z from four frames back must read as stale), on a spinning sphere
and on a camera that looks away for three frames and back, resumed at
every one of its frames; runs whose frame count is and is not a
multiple of the checkpoint interval (which checkpoints exist, by hand,
and a resume from the last one).  Each resumed directory must equal the
uninterrupted run's: every image byte, config.toml, stats.json but for
the wall time and process count (so every virtual-time figure)."""
from __future__ import annotations

import json
import shutil

import pytest

import runutil as U
from mannavisa import cli
from mannavisa.system import checkpoint as ck

#: a spinning sphere whose maps are sent every frame, a frame counter of 2 bits
SCENE = ("display.width=48", "display.height=32", "system.manna_nodes=3", "visa.rm_size=45",
         "system.rm_every_frame=true", "scene.spin_deg_per_frame=11", "visa.fcm_bits=2")
FRAMES = 6


#: a camera that looks at the sphere from 2.5 (frame 0), away (frames 1-3)
#: and back from 6 (frames 4, 5): at frame 4 the 2-bit frame counter is
#: frame 0's again, and the sphere's pixels, untouched for three frames,
#: are drawn farther away than frame 0 left them.  Only the FCM segments
#: initialised in between (one per frame, all three in frames 1-3) keep
#: frame 0's nearer z from hiding them: a resumed run must go on with the
#: segment the uninterrupted one would initialise next.
_AWAY = "target=[50,0,2.5], up=[0,1,0]"
STARE_AWAY = ("display.width=48", "display.height=32", "system.manna_nodes=3", "visa.rm_size=45",
              "visa.fcm_bits=2",
              "camera.keys=[{frame=0, eye=[0,0,2.5], target=[0,0,0], up=[0,1,0]}, "
              f"{{frame=1, eye=[0,0,2.5], {_AWAY}}}, {{frame=3, eye=[0,0,2.5], {_AWAY}}}, "
              "{frame=4, eye=[0,0,6], target=[0,0,0], up=[0,1,0]}, "
              "{frame=5, eye=[0,0,6], target=[0,0,0], up=[0,1,0]}]")


def args(out, frames, every, *extra, scene=SCENE):
    cfg = [] if scene is STARE_AWAY else [U.config("mono")]      # the defaults: no static camera
    return ["run", *cfg, "--out", str(out), "--frames", str(frames), "--checkpoint-every",
            str(every), "--embedded", *U.sets(*scene), *extra]


def stopped_at(out, frames, every, k, scene=SCENE):
    """The run killed at the start of frame k (an injected fault) after its checkpoints."""
    mp = pytest.MonkeyPatch()
    mp.setenv("MANNAVISA_FAULT", f"raise@0@{k}")
    try:
        with pytest.raises(RuntimeError, match=f"injected fault at frame {k}"):
            cli.main(args(out, frames, every, scene=scene))
    finally:
        mp.undo()


def resume(d, capsys):
    rc = cli.main(["run", "--resume", str(d), "--embedded"])
    err = capsys.readouterr().err
    assert rc == 0, err


def names(d):
    return [p.name for _, p in ck.listing(d / "checkpoints")]


@pytest.fixture(scope="module")
def full(tmp_path_factory):
    d = tmp_path_factory.mktemp("pin-ckpt") / "full"
    assert cli.main(args(d, FRAMES, 1)) == 0
    return d


def test_the_frame_counter_wraps_within_the_run(full):
    st = json.loads((full / "stats.json").read_text())
    assert st["provenance"]["config"]["visa"]["fcm_bits"] == 2 and st["frames"] == FRAMES > 2 ** 2
    # every frame draws, and initialises one of the FCM's 2^2 - 1 segments
    seg = -(-48 * 32 // 3)
    for pf in st["per_frame"]:
        c = pf["channels"]["mono"]
        assert c["pixels_written"] > 0 and c["fcm_init_entries"] in (seg, 48 * 32 - 2 * seg)


@pytest.mark.parametrize("k", range(1, FRAMES))
def test_resume_at_every_frame(full, tmp_path, capsys, k):
    d = tmp_path / "run"
    stopped_at(d, FRAMES, 1, k)
    assert names(d)[-1] == ck.file_name(k)
    resume(d, capsys)
    U.same_run(full, d)


@pytest.fixture(scope="module")
def away(tmp_path_factory):
    d = tmp_path_factory.mktemp("pin-away") / "full"
    assert cli.main(args(d, FRAMES, 1, scene=STARE_AWAY)) == 0
    return d


def test_stare_away_draws_the_sphere_again_after_the_wrap(away):
    """The scene does what it is meant to: the sphere in frames 0, 4, 5
    only; at frame 4 all its pixels are written (none hidden by frame
    0's z), as many as at frame 5 from the same place."""
    st = json.loads((away / "stats.json").read_text())
    c = [pf["channels"]["mono"] for pf in st["per_frame"]]
    assert c[0]["pixels_written"] > c[4]["pixels_written"] > 0
    assert [x["pixels_written"] for x in c[1:4]] == [0, 0, 0]
    assert c[4]["pixels_written"] == c[5]["pixels_written"] and c[4]["pixels_hidden"] == c[5]["pixels_hidden"]


@pytest.mark.parametrize("k", range(1, FRAMES))
def test_stare_away_resumed_at_every_frame(away, tmp_path, capsys, k):
    d = tmp_path / "run"
    stopped_at(d, FRAMES, 1, k, scene=STARE_AWAY)
    resume(d, capsys)
    U.same_run(away, d)


@pytest.mark.parametrize("frames,every,kept", [(6, 3, [3]), (7, 3, [3, 6]), (6, 2, [2, 4]), (6, 6, []),
                                               (5, 2, [2, 4])])
def test_checkpoints_of_a_run_and_its_interval(tmp_path, frames, every, kept):
    """A checkpoint after every `every`-th frame, none after the last
    (nothing is left to resume), the newest two kept (--keep-checkpoints:
    a finished run removes them otherwise)."""
    d = tmp_path / "run"
    assert cli.main(args(d, frames, every, "--keep-checkpoints")) == 0
    assert names(d) == [ck.file_name(f) for f in kept]
    assert ck.listing(d / "checkpoints") == [(f, d / "checkpoints" / ck.file_name(f)) for f in kept]
    # without it the finished run leaves none
    e = tmp_path / "plain"
    assert cli.main(args(e, frames, every)) == 0
    assert ck.listing(e / "checkpoints") == []


@pytest.mark.parametrize("frames,every,stop", [(6, 3, 4), (6, 3, 5), (7, 3, 6), (5, 2, 4)])
def test_resume_from_the_last_checkpoint(tmp_path, capsys, frames, every, stop):
    """A frame count that is (6, 3) and is not (7, 3; 5, 2) a multiple of
    the interval, stopped after its last checkpoint: the resumed run ends
    as the uninterrupted one."""
    whole = tmp_path / "whole"
    assert cli.main(args(whole, frames, every)) == 0
    d = tmp_path / "run"
    stopped_at(d, frames, every, stop)
    last = (stop // every) * every
    assert names(d)[-1] == ck.file_name(last)
    resume(d, capsys)
    U.same_run(whole, d)
    # the resumed run wrote no checkpoint past the ones the interval gives
    assert all(f % every == 0 and f < frames for f, _ in ck.listing(d / "checkpoints"))
    shutil.rmtree(whole)
