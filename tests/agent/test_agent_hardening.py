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
        pytest.skip("needs a descriptor limit above 1200")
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


def test_a_connection_flood_is_bounded_logged_and_recovers(served_agent, key_path, caplog) -> None:
    agent, url = served_agent
    address = _tcp_url(url)
    if address is None:
        pytest.skip("TCP only")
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
    # once the attackers leave, a genuine client is served again
    with AgentClient(url, load_key_file(key_path)) as client:
        client.wait_connected()
        assert client.go_to(0.05, 0.0, None, 0.5)


def test_idle_connections_make_room_for_a_live_one(served_agent, key_path) -> None:
    agent, url = served_agent
    address = _tcp_url(url)
    if address is None:
        pytest.skip("TCP only")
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
