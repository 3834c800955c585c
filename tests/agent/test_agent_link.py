"""The agent over real MAVLink 2 on loopback: commands, signing, replay, watchdog, bad input."""

from __future__ import annotations

import os
import socket
import stat
import threading
import time
from pathlib import Path

import pytest

from daq.agent.client import AgentClient, AgentError
from daq.agent.dialect import load_dialect
from daq.agent.keys import KeyFileError, generate_key_file, load_key_file
from daq.agent.server import Agent, Signer
from daq.store.sample import RssiSample


def wait_until(predicate, timeout_s: float = 5.0) -> bool:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(0.02)
    return False


def test_keygen_writes_a_private_key(tmp_path: Path) -> None:
    path = generate_key_file(tmp_path / "k")
    assert stat.S_IMODE(path.stat().st_mode) == 0o600
    assert len(load_key_file(path)) == 32
    with pytest.raises(KeyFileError, match="refusing to overwrite"):
        generate_key_file(path)


def test_key_readable_by_others_is_refused(tmp_path: Path) -> None:
    path = generate_key_file(tmp_path / "k")
    os.chmod(path, 0o644)
    with pytest.raises(KeyFileError, match="chmod 600"):
        load_key_file(path)


def test_malformed_key_is_refused(tmp_path: Path) -> None:
    path = tmp_path / "k"
    path.write_text("not hex\n")
    os.chmod(path, 0o600)
    with pytest.raises(KeyFileError, match="hex"):
        load_key_file(path)


def test_signed_client_drives_measures_and_points(served_agent, key_path, backend) -> None:
    agent, url = served_agent
    with AgentClient(url, load_key_file(key_path)) as client:
        client.wait_connected()
        assert client.target_system == 7
        assert client.go_to(0.3, 0.2, 90.0, 0.5, step=3) is True
        assert wait_until(lambda: client.pose[0] == pytest.approx(0.3, abs=0.01)
                          and client.pose[2] == pytest.approx(90.0, abs=0.5))
        assert client.pose[1] == pytest.approx(0.2, abs=0.01)
        assert client.set_antenna_deg(25.0) == pytest.approx(25.0)
        counted: dict[str, int] = {}
        measuring = threading.Thread(
            target=lambda: counted.setdefault("n", client.measure(step=4, packets=6, dwell_s=8.0)))
        measuring.start()
        assert wait_until(lambda: agent._job is not None)  # the step is open: samples now count
        now = backend.clock.now()
        with backend.lock:
            backend.pending_samples = [RssiSample(now, -50.0 - i, seq=i, channel_mhz=2437.0)
                                       for i in range(5)] + [RssiSample(now, float("nan"), seq=5)]
        measuring.join(timeout=15)
        assert counted["n"] == 6
        assert wait_until(lambda: len(client._samples) >= 6)
        pairs = client.take_samples()
        assert [step for step, _ in pairs] == [4] * 6
        samples = [s for _, s in pairs]
        assert [s.seq for s in samples] == [0, 1, 2, 3, 4, 5]
        assert samples[2].rssi_dbm == pytest.approx(-52.0) and samples[2].channel_mhz == 2437.0
        assert samples[5].lost
        assert abs(samples[0].t_s - client.clock.now()) < 1.0
        assert client.battery_v == pytest.approx(12.9)
    assert backend.calls == ["move_to 0.30 0.20", "turn_to 90.0", "antenna 25.0"]


def test_device_link_loss_shows_in_health(served_agent, key_path, backend) -> None:
    agent, url = served_agent
    from daq.agent.robot import AgentRobot

    robot = AgentRobot("kin", url, str(key_path))
    robot.connect()
    try:
        assert robot.health().link_ok
        backend.link_ok = False
        assert wait_until(lambda: not robot.health().link_ok, timeout_s=3.0)
        assert "base silent" in robot.health().detail
        backend.link_ok = True
        assert wait_until(lambda: robot.health().link_ok, timeout_s=3.0)
    finally:
        robot.close()


def test_agent_robot_stop_cancels_a_move(served_agent, key_path, backend) -> None:
    agent, url = served_agent
    from daq.agent.robot import AgentRobot

    robot = AgentRobot("kin", url, str(key_path))
    robot.connect()
    try:
        t0 = time.monotonic()
        reached = robot.move_to((5.0, 0.0), 0.2, interrupt=lambda: time.monotonic() - t0 > 0.5)
        assert reached is False
        assert wait_until(lambda: not backend.moving)
        assert 0.02 < backend.pose().x_m < 0.5
    finally:
        robot.close()


def test_out_of_range_commands_are_denied(served_agent, key_path, backend) -> None:
    agent, url = served_agent
    with AgentClient(url, load_key_file(key_path)) as client:
        client.wait_connected()
        with pytest.raises(AgentError, match="DENIED"):
            client.set_antenna_deg(170.0)
        with pytest.raises(AgentError, match="DENIED"):
            client.go_to(1e6, 0.0)
        with pytest.raises(AgentError, match="UNSUPPORTED"):
            client.command(client.dialect.MAV_CMD_NAV_LAND, (0, 0, 0, 0, 0, 0, 0), timeout_s=2.0)
    assert backend.calls == []
    assert agent.counts["out_of_range"] == 2


def _raw_sender(url: str):
    scheme, _, rest = url.partition("://")
    host, port = rest.rsplit(":", 1)
    if scheme.endswith("udp"):
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        sock.connect((host, int(port)))
    else:
        sock = socket.create_connection((host, int(port)))
    return sock


def _goto_frame(signer_or_mav, d) -> bytes:
    msg = d.MAVLink_command_long_message(7, 0, d.MAV_CMD_DAQ_GOTO, 0, 1.0, 1.0, float("nan"), 0.5, 0, 0, 0)
    if isinstance(signer_or_mav, Signer):
        return signer_or_mav.pack(msg)
    return bytes(msg.pack(signer_or_mav))


def test_unsigned_wrongly_signed_and_replayed_commands_never_move(served_agent, key_path, tmp_path, backend) -> None:
    agent, url = served_agent
    d = load_dialect()
    sock = _raw_sender(url)
    try:
        unsigned = d.MAVLink(None, srcSystem=200, srcComponent=1)
        sock.send(_goto_frame(unsigned, d))
        other_key = load_key_file(generate_key_file(tmp_path / "other.key"))
        sock.send(_goto_frame(Signer(d, other_key, system_id=201, component_id=1), d))
        assert wait_until(lambda: agent.counts["rejected_unsigned"] >= 1 and agent.counts["rejected_bad_signature"] >= 1)
        # A genuine frame is accepted once; the same bytes replayed are rejected.
        good = Signer(d, load_key_file(key_path), system_id=202, component_id=1, link_id=7)
        stop = d.MAVLink_command_long_message(7, 0, d.MAV_CMD_DO_PAUSE_CONTINUE, 0, 0, 0, 0, 0, 0, 0, 0)
        frame = good.pack(stop)
        sock.send(frame)
        assert wait_until(lambda: agent.counts["authentic"] >= 1)
        sock.send(frame)
        assert wait_until(lambda: agent.counts["rejected_replayed"] >= 1)
    finally:
        sock.close()
    time.sleep(0.2)
    assert backend.calls == []
    assert backend.pose().xy_m == (0.0, 0.0)


def test_forged_future_timestamp_does_not_lock_out_the_supervisor(served_agent, key_path, tmp_path) -> None:
    agent, url = served_agent
    d = load_dialect()
    sock = _raw_sender(url)
    try:
        # same stream identity as the real supervisor (link 0, system 255, GCS component),
        # wrong key, timestamp far in the future
        forger = Signer(d, b"\x01" * 32, system_id=255, component_id=d.MAV_COMP_ID_MISSIONPLANNER,
                        time_source=lambda: 4.0e9)
        msg = d.MAVLink_heartbeat_message(d.MAV_TYPE_GCS, d.MAV_AUTOPILOT_INVALID, 0, 0, 0, 3)
        sock.send(forger.pack(msg))
        assert wait_until(lambda: agent.counts["rejected_bad_signature"] >= 1)
    finally:
        sock.close()
    with AgentClient(url, load_key_file(key_path)) as client:
        client.wait_connected()
        client.stop()


def test_garbage_and_floods_do_not_stop_the_agent(served_agent, key_path) -> None:
    agent, url = served_agent
    sock = _raw_sender(url)
    try:
        for i in range(200):
            sock.send(bytes([0xFD, 9, 0, 0, i & 0xFF]) + os.urandom(30))
    finally:
        sock.close()
    with AgentClient(url, load_key_file(key_path)) as client:
        client.wait_connected()
        assert client.go_to(0.05, 0.0, None, 0.5)


def test_watchdog_stops_the_robot_when_the_supervisor_goes_silent(served_agent, key_path, backend) -> None:
    agent, url = served_agent
    client = AgentClient(url, load_key_file(key_path))
    client.wait_connected()
    d = client.dialect
    # start a long move, then cut the link without a stop command
    client._send(d.MAVLink_command_long_message(7, 0, d.MAV_CMD_DAQ_GOTO, 0, 50.0, 0.0, float("nan"), 0.2, 0, 0, 0))
    assert wait_until(lambda: backend.moving)
    cut_at = time.monotonic()
    client.close()
    assert wait_until(lambda: not backend.moving, timeout_s=4.0)
    assert time.monotonic() - cut_at < 3.0
    assert wait_until(lambda: backend.stops >= 1)
    assert agent.counts["watchdog_stops"] == 1


def test_a_restarted_agent_still_rejects_frames_recorded_before(key_path, backend, tmp_path) -> None:
    from daq.agent.link import LinkAddress, MavLink

    d = load_dialect()
    key = load_key_file(key_path)
    state = tmp_path / "streams.json"
    good = Signer(d, key, system_id=202, component_id=1, link_id=7)
    frame = good.pack(d.MAVLink_command_long_message(7, 0, d.MAV_CMD_DO_PAUSE_CONTINUE, 0, 0, 0, 0, 0, 0, 0, 0))

    def serve_once(send: bytes) -> Agent:
        link = MavLink(d, LinkAddress("udp", "127.0.0.1", 0), server=True)
        agent = Agent(backend, link, key, system_id=7, replay_state=state)
        thread = threading.Thread(target=agent.serve, daemon=True)
        thread.start()
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        sock.sendto(send, ("127.0.0.1", link.bound_port))
        assert wait_until(lambda: sum(agent.counts.values()) >= 1)
        sock.close()
        agent.shutdown()
        thread.join(timeout=5)
        link.close()
        return agent

    first = serve_once(frame)
    assert first.counts["authentic"] == 1 and state.exists()
    assert stat.S_IMODE(state.stat().st_mode) == 0o600
    second = serve_once(frame)  # the same recorded bytes, after a restart
    assert second.counts["rejected_replayed"] == 1 and second.counts["authentic"] == 0
