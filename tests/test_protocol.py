"""Wire messages MANNA -> VISA (mannavisa/system/protocol.py): ps_batch and
rm_block envelopes are validated completely by decode_payload, which raises a
WireError naming the sender for anything malformed, truncated, of another
schema version or layout, or failing a parameter-set checksum; good envelopes
round trip bit-exactly; and the run driver decodes a whole frame's
messages before rendering any, so a bad message leaves the VISA untouched.
"""
from __future__ import annotations

import msgpack
import numpy as np
import pytest

import runutil as U
from mannavisa.system import protocol as proto
from mannavisa.config import load_config
from mannavisa.errors import INPUT_ERRORS, UserError, user_message
from network.errors import WireError
from mannavisa.system.run import Run
from network.host import wire
from network.host.transport import InprocTransport
from visa import paramset as ps

SENDER = "manna node 3 (rank 1)"
RM = 180


def _cfg(*extra):
    return load_config(U.config("mono"), [*U.SMALL, "system.manna_nodes=8", *extra])


@pytest.fixture(scope="module")
def node_msgs():
    """Real messages of MANNA node 3, frame 0: {'ps': [...], 'rm': maps}."""
    cfg = _cfg()
    r = Run(cfg, InprocTransport())
    r.frames_total = 1
    fs = r.scene.state(0)
    msgs = r.nodes[3].frame(0, fs.chans, fs.models)
    pss = [m for m in msgs if m.kind == "pset"]
    assert pss and all(m.payload["data"].shape[1] == 96 for m in pss)
    maps, _ = r.scene.maps("mono", fs.plans["mono"].early[0], 0)
    return {"psets": pss, "maps": np.asarray(maps)}


@pytest.fixture(scope="module")
def phong_msgs():
    cfg = _cfg("visa.shading=phong")
    r = Run(cfg, InprocTransport())
    r.frames_total = 1
    fs = r.scene.state(0)
    msgs = [m for m in r.nodes[3].frame(0, fs.chans, fs.models) if m.kind == "pset"]
    assert msgs and msgs[0].payload.get("side") is not None
    return msgs


def _pset_envelope(m, layout="default"):
    return proto.encode_psets(0, m.channel, m.node, m.seq, m.payload["data"], layout,
                           m.payload.get("side"))


def _repack(env_bytes: bytes, top=None, **body) -> bytes:
    """Re-encode an envelope with some top-level or body fields replaced,
    bypassing the sender-side schema check (what a broken sender emits)."""
    obj = msgpack.unpackb(env_bytes, raw=False)
    obj.update(top or {})
    obj["body"].update(body)
    return msgpack.packb(obj, use_bin_type=True)


def _rejects(data, match=None, layout="default", rm_size=RM):
    with pytest.raises(WireError) as ei:
        proto.decode_payload(data, SENDER, rm_size, layout)
    msg = user_message(ei.value)
    assert SENDER in msg, f"WireError does not name the sender: {msg}"
    assert "\n" not in msg
    if match:
        assert match in msg, msg
    # the network layer's error, an input error to the application
    assert isinstance(ei.value, INPUT_ERRORS) and not isinstance(ei.value, UserError)
    return msg


# ---------------------------------------------------------------- round trip
def test_ps_batch_round_trip_bit_exact(node_msgs):
    for m in node_msgs["psets"]:
        data = _pset_envelope(m)
        kind, body = proto.decode_payload(data, SENDER, RM, "default")
        assert kind == "pset" and body["n"] == len(m.payload["data"]) and body["side"] is None
        again = ps.pack(body["fields"], "default")
        assert again.dtype == np.uint8
        assert again.tobytes() == m.payload["data"].tobytes()
        env = wire.decode_envelope(data)
        assert (env.kind, env.src, env.body["node"], env.body["seq"]) == ("ps_batch", 3, 3, m.seq)


def test_ps_batch_with_phong_side_data_round_trip(phong_msgs):
    for m in phong_msgs:
        kind, body = proto.decode_payload(_pset_envelope(m), SENDER, RM, "default")
        side = np.ascontiguousarray(m.payload["side"], np.float64)
        assert body["side"].shape == (body["n"], 3, 9)
        assert body["side"].tobytes() == side.tobytes()
        assert ps.pack(body["fields"]).tobytes() == m.payload["data"].tobytes()


def test_rm_block_round_trip_bit_exact(node_msgs):
    maps = node_msgs["maps"]
    data = proto.encode_rm(0, 0, 0, 0, maps)
    kind, body = proto.decode_payload(data, SENDER, RM, "default")
    assert kind == "rm"
    assert body["maps"].dtype == np.dtype("<u2") and body["maps"].shape == maps.shape
    assert body["maps"].tobytes() == np.ascontiguousarray(maps, "<u2").tobytes()


# ----------------------------------------------------------------- rejected
def test_malformed(node_msgs):
    good = _pset_envelope(node_msgs["psets"][0])
    for bad in (b"", b"\xc1", b"not msgpack at all", msgpack.packb(7), msgpack.packb([1, 2]),
                msgpack.packb({"magic": "MV"}), good + b"\x00"):
        _rejects(bad)
    _rejects(_repack(good, {"magic": "XX"}), "magic")
    _rejects(_repack(good, {"kind": "no_such_kind"}), "kind")
    _rejects(_repack(good, {"kind": "schedule"}))          # a control envelope is not a payload
    _rejects(_repack(good, n="3"), "ps_batch.n")
    _rejects(_repack(good, data=[1, 2, 3]), "ps_batch.data")
    _rejects(_repack(good, extra=1), "extra")


def test_truncated_at_every_length(node_msgs):
    m = node_msgs["psets"][0]
    data = proto.encode_psets(0, 0, 3, 0, m.payload["data"][:2], "default")
    for k in range(len(data)):
        _rejects(data[:k])
    rm = proto.encode_rm(0, 0, 0, 0, np.arange(3 * 45 * 45, dtype=np.uint16).reshape(3, 45, 45))
    assert proto.decode_payload(rm, SENDER, 45, "default")[0] == "rm"
    for k in range(0, len(rm), 7):
        _rejects(rm[:k], rm_size=45)
    _rejects(rm[:-1], rm_size=45)


def test_wrong_schema_version(node_msgs):
    good = _pset_envelope(node_msgs["psets"][0])
    for v in (0, 2, wire.SCHEMA_VERSION + 1):
        _rejects(_repack(good, {"v": v}), "version")
    _rejects(_repack(good, {"v": "1"}), "version")
    rm = proto.encode_rm(0, 0, 0, 0, node_msgs["maps"])
    _rejects(_repack(rm, {"v": 2}), "version")


def test_wrong_layout(node_msgs):
    m = node_msgs["psets"][0]
    good = _pset_envelope(m)
    # an envelope of another (valid) layout than the VISA is configured for
    compact = ps.pack(ps.unpack(m.payload["data"]), "compact")
    _rejects(proto.encode_psets(0, 0, 3, 0, compact, "compact"), "layout")
    _rejects(good, "layout", layout="compact")
    # unknown layout name
    _rejects(_repack(good, layout="huge"), "layout")
    # record size that does not match n and the data
    _rejects(_repack(good, record_size=95))
    _rejects(_repack(good, n=len(m.payload["data"]) + 1))


def test_record_size_must_match_layout(node_msgs):
    """3 good 96-byte records sent as 'n=4 records of 72 bytes' in the
    default layout: n x record_size equals the data length, but 72 is not
    the default layout's record size; the VISA would render 3 of the 4
    announced parameter sets."""
    d = node_msgs["psets"][0].payload["data"][:3]
    good = proto.encode_psets(0, 0, 3, 0, d, "default")
    _rejects(_repack(good, n=4, record_size=72), "record")


def test_rm_block_wrong_size_or_length(node_msgs):
    maps = node_msgs["maps"]
    data = proto.encode_rm(0, 0, 0, 0, maps)
    _rejects(data, "RM", rm_size=90)
    _rejects(_repack(data, data=b"\x00" * 10), "rm_block.data")
    _rejects(_repack(data, n_maps=maps.shape[0] + 1), "rm_block.data")


@pytest.mark.parametrize("n_maps", [2, 4, 9])
def test_rm_block_more_maps_than_a_bank(n_maps):
    """A bank of the RM memory holds one map (L) or one per colour (R, G, B):
    two maps are neither (the VISA would read a blue map never sent), more
    would overwrite the bank in use (4) or not fit the eight RM memories at
    all (9, the VISA raises in the middle of its frame)."""
    maps = np.zeros((n_maps, 45, 45), np.uint16)
    with pytest.raises(ValueError, match="n_maps"):      # the sender refuses it
        proto.encode_rm(0, 0, 0, 0, maps)
    _rejects(_raw_rm(0, 0, 0, 0, maps), "map", rm_size=45)   # and so does the receiver


def _raw_rm(frame, channel, node, seq, maps):
    """An rm_block packed without the sender-side schema check."""
    return msgpack.packb({"magic": wire.MAGIC, "v": wire.SCHEMA_VERSION, "kind": "rm_block",
                          "src": node, "body": {
                              "frame": frame, "channel": channel, "node": node, "seq": seq,
                              "n_maps": int(maps.shape[0]), "rm_size": int(maps.shape[1]),
                              "data": np.ascontiguousarray(maps, "<u2").tobytes()}},
                         use_bin_type=True)


@pytest.mark.parametrize("rec", [0, 1])
def test_flipped_byte_fails_checksum(node_msgs, rec):
    """Every single flipped byte of a parameter set is caught (header,
    checksum field or any of the 46 checksummed 16-bit words)."""
    d = np.array(node_msgs["psets"][0].payload["data"][:2])
    for pos in range(96):
        for bit in (0x01, 0x80):
            bad = d.copy()
            bad[rec, pos] ^= bit
            msg = _rejects(proto.encode_psets(0, 0, 3, 0, bad, "default"))
            assert f"parameter set {rec}" in msg
            assert ("checksum" in msg) or ("header" in msg), msg


def test_flipped_byte_anywhere_in_envelope_is_wireerror_or_harmless(node_msgs):
    """Flipping any byte of a whole envelope never raises anything but
    WireError; an envelope still accepted has identical parameter sets (the
    flip hit a header value such as the frame or sequence number)."""
    m = node_msgs["psets"][0]
    data = bytearray(proto.encode_psets(0, 0, 3, 0, m.payload["data"][:2], "default"))
    want = m.payload["data"][:2].tobytes()
    for pos in range(len(data)):
        bad = bytearray(data)
        bad[pos] ^= 0x5A
        try:
            kind, body = proto.decode_payload(bytes(bad), SENDER, RM, "default")
        except WireError as e:
            assert SENDER in str(e)
            continue
        if kind == "pset":
            assert ps.pack(body["fields"]).tobytes() == want


# ------------------------------------------- nothing half-applied (run path)
class CorruptingTransport(InprocTransport):
    """In-process transport that damages the last MANNA message of one
    frame on its way to the VISA (inside the bundle of parameter sets)."""

    def __init__(self, corrupt):
        self.corrupt = corrupt
        self.active = False

    def alltoall_bytes(self, chunks):
        out = super().alltoall_bytes(chunks)
        if not self.active:
            return out
        env = wire.decode_envelope(out[0], "bundle")
        items = list(env.body["items"])
        assert wire.decode_envelope(items[-1]).kind == "ps_batch"
        items[-1] = self.corrupt(items[-1])
        return [wire.encode_envelope("bundle", env.src, {"items": items})]


def _flip_data(item):
    obj = msgpack.unpackb(item, raw=False)
    d = bytearray(obj["body"]["data"])
    d[len(d) // 2] ^= 0x10
    obj["body"]["data"] = bytes(d)
    return msgpack.packb(obj, use_bin_type=True)


def _as_rm_block(n_maps):
    """The message replaced by a reflectance-map block (same node and
    sequence number, so the schedule finds it) of n_maps maps."""
    def f(item):
        b = msgpack.unpackb(item, raw=False)["body"]
        return _raw_rm(b["frame"], b["channel"], b["node"], b["seq"],
                       np.zeros((n_maps, RM, RM), np.uint16))
    return f


def _wrong_seq(item):
    b = msgpack.unpackb(item, raw=False)["body"]
    return _repack(item, seq=b["seq"] + 1000)


CORRUPTIONS = {
    "rm-9-maps": _as_rm_block(9),
    "wrong-seq": _wrong_seq,
    "flipped-byte": _flip_data,
    "truncated": lambda item: item[:-7],
    "wrong-version": lambda item: _repack(item, {"v": 2}),
    "wrong-layout": lambda item: _repack(item, layout="compact"),
    "malformed": lambda item: b"\xc1" + item[1:],
}


def _visa_state(vn):
    r = vn.r
    st = {"color": r.fb.color.copy(), "zmem": r.zf.zmem.copy(), "fcm": r.zf.fcm.copy(),
          "fc": np.array(r.zf.fc).copy(), "rms": r.rms.copy(), "t": r.t, "frame": r.frame,
          "image": r.image().copy(), "back": r.fb.back, "busy": vn.busy}
    return st


@pytest.mark.parametrize("how", sorted(CORRUPTIONS))
def test_bad_last_message_leaves_visa_untouched(how):
    cfg = _cfg("scene.spin_deg_per_frame=5", "scene.polygon_pixels=4")
    tp = CorruptingTransport(CORRUPTIONS[how])
    r = Run(cfg, tp)
    r.frames_total = 3
    r.frame(0)                          # a good frame: the VISA holds a picture
    vn = r.visas[0]
    before = _visa_state(vn)
    assert before["image"].any()
    images_before = {k: v.copy() for k, v in r.images.items()}
    tp.active = True
    with pytest.raises(Exception) as ei:
        r.frame(1)
    err = f"{type(ei.value).__name__}: {ei.value}"
    after = _visa_state(vn)
    changed = [k for k in before if not np.array_equal(before[k], after[k])]
    assert not changed, f"VISA state {changed} changed by a rejected frame ({err})"
    assert isinstance(ei.value, WireError), f"rejected with {err}, not a WireError"
    assert "rank 0" in str(ei.value) or "manna node" in str(ei.value), str(ei.value)
    assert r.frame_times == r.frame_times[:1] and len(r.per_frame) == 1
    for k, v in images_before.items():
        assert np.array_equal(v, r.images[k])
