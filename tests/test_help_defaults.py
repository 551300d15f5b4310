"""Every `--help` default is the default: each option of every command
whose help says "(default N)" parses to N, and the defaults described in
words (--frames of run, --checkpoint-every, --np) are what the commands
do."""
from __future__ import annotations

import argparse
import re

import pytest

from mannavisa import cli, study_commands
from mannavisa.system.checkpoint import DEFAULT_EVERY, default_every


def _commands(p=None, name=("mannavisa",)):
    p = p or cli.build_parser()
    for a in p._actions:
        if isinstance(a, argparse._SubParsersAction):
            for n, sp in a.choices.items():
                yield from _commands(sp, name + (n,))
    yield " ".join(name), p


COMMANDS = dict(_commands())
NUMBER = re.compile(r"\(default:? (-?\d+(?:\.\d+)?)(?=[);:])")


def _helps(p):
    return [(a, a.help % {"default": p.get_default(a.dest)} if a.help and "%(default)" in a.help else a.help)
            for a in p._actions if a.help and a.help is not argparse.SUPPRESS]


@pytest.mark.parametrize("name", sorted(COMMANDS))
def test_number_defaults_in_help_are_the_defaults(name):
    p = COMMANDS[name]
    for a, text in _helps(p):
        m = NUMBER.search(text)
        if not m or a.dest == "frames" and name == "mannavisa run":
            continue
        assert p.get_default(a.dest) == type(p.get_default(a.dest))(m.group(1)), (name, a.option_strings, text)


def test_study_bandwidth_runs_the_frames_its_help_gives(monkeypatch):
    """The issue's case: --help said 1, the study ran 2."""
    seen = {}

    def fake(config, out, sweeps, overrides=(), frames=0, **kw):
        seen["frames"] = frames
        return []
    monkeypatch.setattr(study_commands, "bandwidth_study", fake)
    monkeypatch.setattr(study_commands, "prepare_out", lambda out, force: out)
    cli.main(["study", "bandwidth", "--out", "x", "--sweep", "system.link_bandwidth=50e6"])
    text = dict((a.dest, t) for a, t in _helps(COMMANDS["mannavisa study bandwidth"]))["frames"]
    assert f"(default {seen['frames']}" in text, text


def test_run_defaults_in_words():
    p = COMMANDS["mannavisa run"]
    helps = {a.dest: t for a, t in _helps(p)}
    # --frames: 1 (a resumed run: its own, tests/test_checkpoint.py)
    args = p.parse_args(["--out", "x"])
    cfg = cli._load(args)
    assert "(default 1;" in helps["frames"] and args.frames == 1 and cfg is not None
    # --checkpoint-every: 50 for runs longer than 50 frames, else none
    assert f"(default: {DEFAULT_EVERY} for runs longer than {DEFAULT_EVERY} frames; 0: none)" in helps["checkpoint_every"]
    assert default_every(DEFAULT_EVERY) == 0 and default_every(DEFAULT_EVERY + 1) == DEFAULT_EVERY
    assert "(default: channels + 1)" in helps["np"]
    assert "(default: a finished run removes it)" in helps["keep_checkpoints"]
