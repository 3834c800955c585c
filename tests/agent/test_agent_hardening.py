"""The agent under attack and overload: descriptor exhaustion, connection floods, crashes, bad input."""

from __future__ import annotations

import logging
import os
import socket
import time
from pathlib import Path

import pytest

from daq.agent.client import AgentClient
from daq.agent.dialect import load_dialect
from daq.agent.keys import load_key_file
from daq.agent.link import LinkAddress, MavLink


def wait_until(predicate, timeout_s: float = 5.0) -> bool:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(0.02)
    return False


def _tcp_url(url: str) -> tuple[str, int] | None:
    if not url.startswith("mavlink+tcp://"):
        return None
    host, port = url.removeprefix("mavlink+tcp://").rsplit(":", 1)
    return host, int(port)


def test_descriptors_past_1024_do_not_make_the_link_deaf() -> None:
    """select() cannot watch a descriptor >= 1024; the link must still hear every peer."""
    import resource

    soft, hard = resource.getrlimit(resource.RLIMIT_NOFILE)
    if soft < 1200 and hard < 1200:
        assert os.environ.get("CI") != "true", f"CI needs a descriptor limit above 1200 (hard {hard})"
        pytest.skip(f"needs a descriptor limit above 1200 (hard {hard})")
    if soft < 1200:
        resource.setrlimit(resource.RLIMIT_NOFILE, (1200, hard))
    d = load_dialect()
    server = MavLink(d, LinkAddress("tcp", "127.0.0.1", 0), server=True)
    probe = os.open(os.devnull, os.O_RDONLY)
    os.close(probe)
    filler = [os.open(os.devnull, os.O_RDONLY) for _ in range(max(0, 1030 - probe))]
    client = None
    try:
        client = MavLink(d, LinkAddress("tcp", "127.0.0.1", server.bound_port), server=False)
        mav = d.MAVLink(None, srcSystem=9, srcComponent=1)
        heard: list = []
        deadline = time.monotonic() + 5.0
        while not heard and time.monotonic() < deadline:
            client.send(bytes(d.MAVLink_heartbeat_message(6, 8, 0, 0, 3, 3).pack(mav)))
            heard = server.receive(timeout_s=0.1)
        assert heard and heard[0][0].get_type() == "HEARTBEAT"
    finally:
        if client is not None:
            client.close()
        server.close()
        for fd in filler:
            os.close(fd)


@pytest.mark.parametrize("served_agent", ["tcp"], indirect=True)  # connections are a TCP matter
def test_a_connection_flood_is_bounded_logged_and_recovers(served_agent, key_path, caplog) -> None:
    agent, url = served_agent
    address = _tcp_url(url)
    assert address is not None
    caplog.set_level(logging.WARNING, logger="daq.agent.link")
    attackers = []
    try:
        for _ in range(3 * agent.link.max_tcp_peers):
            attackers.append(socket.create_connection(address))
            attackers[-1].sendall(b"\xfd\x09garbage")  # active, so not evicted as idle
        assert wait_until(lambda: agent.link.counts["refused_full"] >= agent.link.max_tcp_peers)
        assert len(agent.link.peers()) <= agent.link.max_tcp_peers
        assert any("refusing TCP connections" in r.getMessage() for r in caplog.records)
    finally:
        for sock in attackers:
            sock.close()
    # once the attackers leave (and the agent has seen them go), a genuine client is served again
    assert wait_until(lambda: agent.link.peers() == [])
    with AgentClient(url, load_key_file(key_path)) as client:
        client.wait_connected()
        assert client.go_to(0.05, 0.0, None, 0.5)


@pytest.mark.parametrize("served_agent", ["tcp"], indirect=True)
def test_idle_connections_make_room_for_a_live_one(served_agent, key_path) -> None:
    agent, url = served_agent
    address = _tcp_url(url)
    assert address is not None
    agent.link.evict_idle_s = 0.0  # any connection quieter than the newcomer gives way
    idle = [socket.create_connection(address) for _ in range(agent.link.max_tcp_peers)]
    try:
        assert wait_until(lambda: len(agent.link.peers()) == agent.link.max_tcp_peers)
        # a genuine client while the idle ones still hold every slot: the silent ones give way
        with AgentClient(url, load_key_file(key_path)) as client:
            client.wait_connected(timeout_s=10.0)
            assert client.go_to(0.05, 0.0, None, 0.5)
        assert agent.link.counts["idle_evicted"] >= 1
    finally:
        for sock in idle:
            sock.close()


def _udp_agent(backend, key: bytes, *, system_id: int = 7, replay_state: Path | None = None):
    import threading

    from daq.agent.server import Agent

    link = MavLink(load_dialect(), LinkAddress("udp", "127.0.0.1", 0), server=True)
    agent = Agent(backend, link, key, system_id=system_id, replay_state=replay_state,
                  antenna_limits_deg=(-60.0, 60.0))
    thread = threading.Thread(target=agent.serve, daemon=True)
    thread.start()

    def stop() -> None:
        agent.shutdown()
        thread.join(timeout=5)
        link.close()

    return agent, link.bound_port, stop


def test_a_command_obeyed_just_before_kill_9_stays_a_replay_after_restart(key_path, backend, tmp_path) -> None:
    """What is on disk when the robot starts moving is what a kill -9 leaves: it must already
    hold the command's timestamp, so the recorded frame is refused by the restarted agent."""
    import shutil

    from daq.agent.server import Signer

    d = load_dialect()
    key = load_key_file(key_path)
    state = tmp_path / "streams.json"
    crashed = tmp_path / "streams-at-kill.json"
    supervisor = Signer(d, key, system_id=255, component_id=d.MAV_COMP_ID_MISSIONPLANNER, link_id=7)
    goto = supervisor.pack(d.MAVLink_command_long_message(
        7, 0, d.MAV_CMD_DAQ_GOTO, 0, 0.5, 0.0, float("nan"), 0.5, 0, 0, 0))
    first, port, stop_first = _udp_agent(backend, key, replay_state=state)
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        sock.sendto(goto, ("127.0.0.1", port))
        assert wait_until(lambda: backend.moving)
        if state.exists():
            shutil.copy(state, crashed)  # the state a kill -9 at this instant leaves behind
    finally:
        stop_first()
    assert crashed.exists(), "nothing was persisted before the robot moved"
    moves_before = len(backend.calls)
    second, port, stop_second = _udp_agent(backend, key, replay_state=crashed)
    try:
        sock.sendto(goto, ("127.0.0.1", port))
        assert wait_until(lambda: sum(second.counts.values()) >= 1)
    finally:
        stop_second()
        sock.close()
    assert second.counts["rejected_replayed"] == 1 and second.counts["authentic"] == 0
    assert len(backend.calls) == moves_before


def test_frames_are_bound_to_their_robot(key_path, backend) -> None:
    """One key on every robot: robot 1's uplink relayed to robot 2 moves nothing, and a client
    for robot 1 does not adopt robot 2's telemetry."""
    from daq.agent.client import AgentError
    from daq.agent.server import Signer

    d = load_dialect()
    key = load_key_file(key_path)
    agent_b, port_b, stop_b = _udp_agent(backend, key, system_id=2)
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        for_robot_1 = Signer(d, key, system_id=255, component_id=d.MAV_COMP_ID_MISSIONPLANNER, link_id=1)
        sock.sendto(for_robot_1.pack(d.MAVLink_command_long_message(
            0, 0, d.MAV_CMD_DAQ_GOTO, 0, 0.5, 0.0, float("nan"), 0.5, 0, 0, 0)), ("127.0.0.1", port_b))
        assert wait_until(lambda: agent_b.counts["rejected_wrong_stream"] >= 1)
        with AgentClient(f"mavlink+udp://127.0.0.1:{port_b}?system_id=1", key) as client:
            with pytest.raises(AgentError, match="no signed heartbeat"):
                client.wait_connected(timeout_s=1.5)
            assert client.counts["rejected_wrong_stream"] >= 1
            assert client.target_system is None
        # the right robot's client is served
        with AgentClient(f"mavlink+udp://127.0.0.1:{port_b}?system_id=2", key) as client:
            client.wait_connected()
            assert client.go_to(0.05, 0.0, None, 0.5)
    finally:
        stop_b()
        sock.close()
    assert backend.calls == ["move_to 0.05 0.00"]


def test_the_sampler_survives_a_lost_pose_and_bad_samples(served_agent, key_path, backend) -> None:
    import math
    import threading

    from daq.store.sample import RssiSample

    agent, url = served_agent
    with AgentClient(url, load_key_file(key_path)) as client:
        client.wait_connected()
        # a lost base link: the pose reads NaN while samples still come in
        with backend.lock:
            backend.x_m = backend.y_m = backend.heading_deg = math.nan
            backend.pending_samples = [RssiSample(backend.clock.now(), -60.0, seq=1, channel_mhz=1e9)]
        assert wait_until(lambda: len(client._samples) >= 1)
        with backend.lock:
            backend.x_m = backend.y_m = backend.heading_deg = 0.0
        # a step number past uint32 is refused, not passed on to struct.pack
        with pytest.raises(Exception, match="DENIED"):
            client.go_to(0.1, 0.0, None, 0.5, step=2**32)
        counted: dict[str, int] = {}
        measuring = threading.Thread(
            target=lambda: counted.setdefault("n", client.measure(step=9, packets=3, dwell_s=8.0)))
        measuring.start()
        assert wait_until(lambda: agent._job is not None)
        with backend.lock:
            backend.pending_samples = [RssiSample(backend.clock.now(), -50.0, seq=i) for i in range(3)]
        measuring.join(timeout=15)
        assert counted.get("n") == 3
        assert wait_until(lambda: len(client._samples) >= 4)
    samples = [s for _, s in client.take_samples()]
    assert samples[0].rssi_dbm == pytest.approx(-60.0) and samples[0].channel_mhz is None
    assert [s.seq for s in samples[1:]] == [0, 1, 2]
    assert agent.counts["out_of_range"] == 1


@pytest.mark.parametrize("served_agent", ["udp"], indirect=True)  # reflection is a UDP matter
def test_one_unsigned_heartbeat_earns_at_most_one_datagram(served_agent) -> None:
    agent, url = served_agent
    assert url.startswith("mavlink+udp://")
    d = load_dialect()
    host, port = url.removeprefix("mavlink+udp://").rsplit(":", 1)
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.settimeout(0.2)
    try:
        mav = d.MAVLink(None, srcSystem=250, srcComponent=1)
        sock.sendto(bytes(d.MAVLink_heartbeat_message(6, 8, 0, 0, 0, 3).pack(mav)), (host, int(port)))
        received = 0
        deadline = time.monotonic() + 2.0
        while time.monotonic() < deadline:
            try:
                sock.recvfrom(4096)
                received += 1
            except TimeoutError:
                pass
    finally:
        sock.close()
    assert received <= 1
    assert agent.counts["rejected_unsigned"] == 1
