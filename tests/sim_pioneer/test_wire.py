"""The simulator over a real TCP socket and a real pty, driven by a scripted raw client.

These test the real-time server itself, so they run at real time (scale 1) wherever the client's
timing matters: a time scale would multiply every scheduling delay of a loaded machine.
"""

from __future__ import annotations

import socket
import statistics
import time
from itertools import pairwise

import pytest

from daq.protocols import p2os
from daq.protocols.p2os import (
    Cmd,
    ConfigPacket,
    EncoderPacket,
    GyroPacket,
    SimStatPacket,
    Sip,
    SyncReply,
    encode_command,
    encode_sim_set_pose,
    th_raw_to_deg,
    unwrap_delta_15bit,
)
from daq.sim.pioneer import PioneerErrors, PioneerModel

from .conftest import RawClient, Received, Served, load_trace


def handshake(c: RawClient) -> list[Received]:
    got = []
    for n in (0, 1, 2):
        c.command(n)
        got.append(c.wait_for(SyncReply))
    c.command(Cmd.OPEN, 1)
    c.command(Cmd.CONFIG, 1)
    got.append(c.wait_for(ConfigPacket))
    return got


def sips(rs: list[Received]) -> list[Received]:
    return [r for r in rs if isinstance(r.packet, Sip)]


def test_replay_of_aria_session_gets_amrisim_shaped_answers(serve) -> None:
    # the 30 s session at its recorded pace: the client's scheduling delays stay real seconds
    s: Served = serve(PioneerModel(seed=3, name="daqsim"))
    c = s.client()
    rows = load_trace()
    for t, direction, raw in rows:
        if direction != "C2R":
            continue
        wait = t - c.now()
        if wait > 0:
            c.pump(wait)
        c.send(raw)
    c.pump(0.3)
    ours = c.received
    theirs = [p2os.parse_server_packet(raw[3:-2]) for _t, d, raw in rows if d == "R2C"]
    their_len = [len(raw) for _t, d, raw in rows if d == "R2C"]
    # Handshake answers: SYNC0 and SYNC1 echoes byte-identical, SYNC2 the same shape.
    assert [type(r.packet) for r in ours[:3]] == [SyncReply] * 3
    assert [r.length for r in ours[:2]] == their_len[:2] == [6, 6]
    assert ours[2].packet == SyncReply(2, "daqsim", "Pioneer", "p3at")
    assert ours[2].length - len("daqsim") == their_len[2] - len("AMRISim")
    assert isinstance(theirs[2], SyncReply) and theirs[2].subclass == "p3at"
    # One CONFIGpac, with serial SIM, like AMRISim.
    cfgs = [r.packet for r in ours if isinstance(r.packet, ConfigPacket)]
    assert len(cfgs) == 1 and cfgs[0].serial_num == "SIM" and cfgs[0].subtype == "p3at"
    # SIPs: same length as AMRISim's (16 sonar readings and the same trailing fields).
    our_sips = sips(ours)
    their_sip_len = {n for n, p in zip(their_len, theirs, strict=False) if isinstance(p, Sip)}
    assert their_sip_len == {89}
    assert {r.length for r in our_sips} == {89}
    assert abs(len(our_sips) - 301) <= 25
    assert {r.packet.packet_type for r in our_sips} == {0x32, 0x33}
    spacing_s = statistics.median(b.t_s - a.t_s for a, b in pairwise(our_sips))
    assert spacing_s == pytest.approx(0.1, abs=0.03)
    assert {type(r.packet) for r in ours} == {SyncReply, ConfigPacket, Sip}
    # The motion ends near where AMRISim's did (1737 mm, -549 mm, -46.9 deg in p3at units); the
    # client's send times jitter by scheduling delays, hence the margins.
    x = y = 0.0
    for a, b in pairwise(our_sips):
        x += unwrap_delta_15bit(a.packet.x_raw, b.packet.x_raw) * 0.465
        y += unwrap_delta_15bit(a.packet.y_raw, b.packet.y_raw) * 0.465
    last = our_sips[-1].packet
    assert last.left_vel_mm_s == last.right_vel_mm_s == 0
    assert x == pytest.approx(1737, abs=350)
    assert y == pytest.approx(-549, abs=350)
    assert th_raw_to_deg(last.th_raw) == pytest.approx(-46.9, abs=15)


def test_sips_every_100_ms_motors_disabled_after_open(serve) -> None:
    s: Served = serve()
    c = s.client()
    handshake(c)
    got = sips(c.pump(1.25))
    assert len(got) >= 10
    gaps = [b.t_s - a.t_s for a, b in pairwise(got)]
    assert statistics.median(gaps) == pytest.approx(0.1, abs=0.01)
    assert all(r.packet.packet_type == 0x32 and not r.packet.motors_enabled for r in got)
    assert all(r.packet.flags == 0x1E for r in got)  # sonar arrays on, like AMRISim


def _vel(r: Received) -> float:
    p = r.packet
    return (p.left_vel_mm_s + p.right_vel_mm_s) / 2


def test_watchdog_stops_within_2s_cycle_and_decel_then_resumes(serve) -> None:
    s: Served = serve()  # real time: the watchdog window is measured by the client
    c = s.client()
    handshake(c)
    c.command(Cmd.ENABLE, 1)
    c.command(Cmd.SETA, -300)
    c.command(Cmd.VEL, 300)
    for _ in range(8):  # keep alive for 2 s
        c.pump(0.25)
        c.command(Cmd.PULSE)
    t_last = c.now()
    assert _vel(sips(c.received)[-1]) == pytest.approx(300, abs=1)
    after = sips(c.pump(4.5))
    t_rel = [r.t_s - t_last for r in after]
    v = [_vel(r) for r in after]
    # Still moving just before the watchdog (2.0 s), stopped by 2.0 + 0.1 + 1.0 s (+ jitter).
    assert all(vi > 250 for ti, vi in zip(t_rel, v, strict=False) if ti < 1.8)
    stopped = [ti for ti, vi in zip(t_rel, v, strict=False) if vi == 0]
    assert stopped and 2.0 < stopped[0] <= 3.1 + 0.4
    assert all(vi == 0 for ti, vi in zip(t_rel, v, strict=False) if ti > 3.5)
    with s.server.lock:
        assert s.model.watchdog_tripped and s.model.motors_enabled
    # Packets resume: the robot heads back toward the kept setpoint (300 mm/s).
    for _ in range(8):
        c.command(Cmd.PULSE)
        c.pump(0.25)
    assert _vel(sips(c.received)[-1]) == pytest.approx(300, abs=1)


def test_client_turnover(serve) -> None:
    s: Served = serve()
    c = s.client()
    handshake(c)
    c.command(Cmd.ENABLE, 1)
    c.command(Cmd.VEL, 200)
    c.pump(0.3)
    c.close()
    time.sleep(0.2)
    c2 = s.client()
    if s.transport == "tcp":
        # AMRISim-like: the session ended with the client; a new one handshakes from scratch.
        assert sips(c2.pump(0.3)) == []
        handshake(c2)
        first = c2.wait_for(Sip)
        assert not first.packet.motors_enabled
    else:
        # Serial-like: the robot is still open and streaming; ARIA's recovery is CLOSE + resync.
        first = c2.wait_for(Sip, 1.0)
        assert first.packet.motors_enabled and _vel(first) > 0
        c2.command(Cmd.CLOSE, 1)
        c2.pump(0.3)
        handshake(c2)
        assert not c2.wait_for(Sip).packet.motors_enabled
    c2.command(Cmd.CLOSE, 1)
    c2.pump(0.25)
    assert sips(c2.pump(0.25)) == []
    assert s.server.clients_served == 2


def test_encoder_gyro_and_simstat_streams(serve) -> None:
    model = PioneerModel(seed=5, errors=PioneerErrors(left_wheel_scale=1.03, wheelbase_scale=1.4))
    s: Served = serve(model)  # real time: SIMSTAT is compared with the model's pose as it moves
    c = s.client()
    handshake(c)
    c.command(Cmd.ENCODER, 2)
    c.command(Cmd.GYRO, 1)
    c.command(Cmd.SIM_STAT, 2)
    c.command(Cmd.ENABLE, 1)
    c.command(Cmd.VEL, 400)
    c.command(Cmd.RVEL, 20)
    got = []
    for _ in range(12):  # 6 s of driving, a PULSE every 0.5 s
        got += c.pump(0.5)
        c.command(Cmd.PULSE)
    kinds = [type(r.packet) for r in got]
    # After the first streamed cycle each cycle is GYROpac, SIP, ENCODERpac, SIMSTAT.
    i = kinds.index(GyroPacket)
    cycle = kinds[i:i + 4]
    assert cycle == [GyroPacket, Sip, EncoderPacket, SimStatPacket]
    gyro = [r.packet for r in got if isinstance(r.packet, GyroPacket)]
    assert all(len(g.readings) == 4 for g in gyro[1:])
    turning = [rate for g in gyro[-5:] for rate, _t in g.readings]
    assert all(rate < 500 for rate in turning)  # CCW turn: below the 512 centre
    enc = [r.packet for r in got if isinstance(r.packet, EncoderPacket)]
    assert enc[-1].left_ticks > 0 and enc[-1].right_ticks > enc[-1].left_ticks
    # SIMSTAT true pose vs SIP odometry: they diverge under the injected errors.
    stat = [r.packet for r in got if isinstance(r.packet, SimStatPacket)][-1]
    with s.server.lock:
        odo = s.model.odometry_pose
        true = s.model.true_pose
    assert abs(stat.true_th_deg - true[2]) < 5
    assert abs(true[2] - odo[2]) > 3
    # One-shot SIM_STAT answers at once; SIM_SET_POSE moves truth only.
    c.command(Cmd.SIM_STAT, 0)
    c.pump(0.2)  # drain SIMSTATs already on the way
    c.send(encode_sim_set_pose(5000, -3000, 90))
    c.command(Cmd.SIM_STAT, 1)
    one = c.wait_for(SimStatPacket)
    assert (one.packet.true_x_mm, one.packet.true_y_mm) == pytest.approx((5000, -3000), abs=30)
    assert one.packet.flags & 0x04
    with s.server.lock:
        assert abs(s.model.odometry_pose[0] - 5000) > 1000


def test_sim_exit_stops_the_server(serve) -> None:
    s: Served = serve()
    c = s.client()
    handshake(c)
    c.command(Cmd.SIM_EXIT, 3)
    assert s.server.wait(2.0)
    assert s.model.exit_code == 3


def test_link_faults(serve) -> None:
    s: Served = serve()
    c = s.client()
    handshake(c)
    c.pump(0.2)
    s.server.set_faults(mute=True)
    assert sips(c.pump(0.5)) == []
    s.server.set_faults(mute=False)
    assert len(sips(c.pump(0.35))) >= 2
    bad_before = c.decoder.stats.bad_checksum
    s.server.set_faults(corrupt_next=3)
    c.pump(0.5)
    assert c.decoder.stats.bad_checksum - bad_before == 3
    n = len(sips(c.received))
    s.server.set_faults(drop_next=2)
    c.pump(0.5)
    assert 1 <= len(sips(c.received)) - n <= 4
    assert s.server.faults.frames_dropped >= 2 + 4
    s.server.hold_output(0.6)
    burst = sips(c.pump(1.0))
    times = [r.t_s for r in burst]
    assert len(burst) >= 8
    assert sum(1 for t in times if abs(t - times[0]) < 0.02) >= 4  # held SIPs came at once
    # Deaf: commands are lost, so the robot does not move.
    s.server.set_faults(deaf=True)
    c.command(Cmd.ENABLE, 1)
    c.command(Cmd.VEL, 300)
    assert all(_vel(r) == 0 for r in sips(c.pump(0.5)))
    s.server.set_faults(deaf=False)
    c.command(Cmd.ENABLE, 1)
    c.command(Cmd.VEL, 300)
    c.pump(1.3)
    assert _vel(sips(c.received)[-1]) == pytest.approx(300, abs=1)
    with pytest.raises(AttributeError, match="unknown link fault"):
        s.server.set_faults(silence=True)


def test_client_that_stops_reading_does_not_stall_the_robot(serve) -> None:
    # the time scale only makes the model's output fast (1000 SIPs per real second)
    s: Served = serve(time_scale=100.0)
    c = s.client()
    if c.sock is not None:
        c.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)
    # the whole handshake in one write: at 100× the model allows it only 0.1 real seconds
    c.send(b"".join(encode_command(n) for n in (0, 1, 2))
           + encode_command(Cmd.OPEN, 1) + encode_command(Cmd.CONFIG, 1))
    c.wait_for(ConfigPacket)
    t0 = s.server.snapshot()["time_s"]
    deadline = time.monotonic() + 60.0
    while s.server.snapshot()["time_s"] - t0 < 150:  # 1500 SIPs unread, the model going on
        assert time.monotonic() < deadline, "the server stopped while its client did not read"
        time.sleep(0.05)
    got = sips(c.pump(0.5))
    assert len(got) > 10  # stale, then fresh: the stream goes on
    assert s.server.error is None
