"""Whatever a client sends, the simulator never raises and keeps a sane state."""

from __future__ import annotations

import math

from hypothesis import given, settings
from hypothesis import strategies as st

from daq.protocols.p2os import CommandPacket, ServerPacketDecoder, encode_command, frame
from daq.sim.pioneer import PioneerModel, PioneerWire

commands = st.builds(
    CommandPacket,
    command=st.integers(0, 255),
    arg_type=st.one_of(st.none(), st.sampled_from([0x3B, 0x1B, 0x2B, 0x00, 0x77])),
    value=st.one_of(st.none(), st.integers(-65535, 65535)),
    data=st.binary(max_size=16),
)


@settings(max_examples=60, deadline=None)
@given(cmds=st.lists(st.tuples(commands, st.floats(0.0, 0.7)), max_size=40))
def test_model_never_raises_on_any_command(cmds: list[tuple[CommandPacket, float]]) -> None:
    m = PioneerModel(seed=1)
    t = 0.0
    dec = ServerPacketDecoder()
    for n in (0, 1, 2):
        m.handle(CommandPacket(n, None, None, b""), t)
    m.handle(CommandPacket(1, 0x3B, 1, b"\x01\x00"), t)
    for cmd, dt in cmds:
        t += dt
        for f in m.handle(cmd, t) + m.step(t + 0.05):
            dec.feed(f)
    assert dec.stats.bad_checksum == 0 and dec.stats.malformed == 0
    assert all(math.isfinite(v) for v in m.true_pose + m.odometry_pose)


wire_frames = st.one_of(
    st.builds(encode_command, st.integers(0, 255), st.integers(-32767, 32767)),
    st.builds(lambda c: encode_command(c), st.integers(0, 255)),
    st.builds(lambda b: frame(b), st.binary(min_size=1, max_size=40)),
    st.binary(max_size=20),
)


@settings(max_examples=60, deadline=None)
@given(chunks=st.lists(wire_frames, max_size=30))
def test_wire_adapter_never_raises_on_any_bytes(chunks: list[bytes]) -> None:
    wire = PioneerWire(PioneerModel(seed=2))
    t = 0.0
    wire.on_connect(t, persistent_link=False)
    for n in (0, 1, 2):
        wire.on_bytes(encode_command(n), t)
    wire.on_bytes(encode_command(1, 1), t)
    for c in chunks:
        t += 0.04
        wire.on_bytes(c, t)
        wire.poll(t)
    wire.on_disconnect(t, persistent_link=False)
    assert not wire.model.connected


@settings(max_examples=40, deadline=None)
@given(
    noise=st.floats(0, 1e7),
    slip=st.floats(0, 5),
    scale=st.floats(1e-3, 1e3),
    pose=st.tuples(st.floats(-1e12, 1e12), st.floats(-1e12, 1e12), st.floats(-1e6, 1e6)),
)
def test_extreme_errors_and_poses_still_encode(
    noise: float, slip: float, scale: float, pose: tuple[float, float, float]
) -> None:
    from daq.sim.pioneer import PioneerErrors

    errors = PioneerErrors(encoder_noise_ticks=noise, slip_fraction=slip, left_wheel_scale=scale,
                           gyro_noise_deg_s=noise)
    m = PioneerModel(errors=errors, seed=3)
    t = 0.0
    for n in (0, 1, 2):
        m.handle(CommandPacket(n, None, None, b""), t)
    for c, v in ((1, 1), (4, 1), (58, 1), (19, 2), (237, 2), (11, 500), (21, 30)):
        m.handle(CommandPacket(c, 0x3B if v >= 0 else 0x1B, v, b""), t)
    m.set_true_pose(*pose)
    dec = ServerPacketDecoder()
    for _ in range(5):
        t += 0.1
        for f in m.step(t):
            dec.feed(f)
    assert dec.stats.frames >= 10 and dec.stats.malformed == 0
