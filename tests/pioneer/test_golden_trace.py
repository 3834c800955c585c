"""Golden check against the reference client: replaying AMRISim's side of the ARIA capture,
our handshake and disconnect send the same packets in the same order as ARIA did.

The replay and the driver share a `VirtualClock`, so the log is played at its recorded pace in
virtual time and the outcome does not depend on the machine's speed or load.
"""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import pytest

from daq.clock import VirtualClock
from daq.devices.pioneer import Pioneer
from daq.protocols.p2os import Cmd, Sip, encode_command
from daq.transport.replay import ReplayTransport
from daq.transport.wirelog import read_wire_log

TRACE = Path(__file__).parents[1] / "data" / "p2os" / "aria-amrisim-session.txt"
PULSE = encode_command(Cmd.PULSE)
ENABLE1 = encode_command(Cmd.ENABLE, 1)


@pytest.fixture
def clock() -> Iterator[VirtualClock]:
    clock = VirtualClock()
    yield clock
    clock.detach()


def test_handshake_matches_aria_packet_for_packet(clock: VirtualClock) -> None:
    c2r = [c.data for c in read_wire_log(TRACE) if c.direction == "C2R"]
    # ARIA's connect up to the application's ENABLE 1. The first packet is SYNC0 (same bytes
    # as PULSE); later PULSEs are keep-alives whose timing differs between runs.
    reference = [c2r[0]] + [p for p in c2r[1:c2r.index(ENABLE1) + 1] if p != PULSE]
    assert len(reference) == 13
    transport = ReplayTransport(TRACE, speed=1.0, clock=clock)
    robot = Pioneer(transport, clock=clock)
    try:
        robot.connect()
        ours = [transport.written[0]] + [p for p in transport.written[1:] if p != PULSE]
        assert ours == reference
        assert robot.identity is not None and robot.identity.name == "AMRISim"
        assert robot.config is not None and robot.config.trans_vel_max == 3000
        robot.wait_for(Sip, timeout_s=1.0)
    finally:
        robot.close()
    tail = [p for p in transport.written[-4:]]
    assert tail == [encode_command(Cmd.VEL, 0), encode_command(Cmd.RVEL, 0),
                    encode_command(Cmd.ENABLE, 0), c2r[-1]]
    assert c2r[-2:] == tail[-2:]  # ENABLE 0, CLOSE int 1 as ARIA ends


def test_odometry_over_the_whole_capture_matches_arias_final_pose(clock: VirtualClock) -> None:
    # The capture's last SIP: XPOS 3735, YPOS 0xFB64 (-1180, AMRISim's signed form), THPOS -534;
    # ARIA's p3at units make that about (1737 mm, -549 mm, -46.9°).
    log_s = read_wire_log(TRACE)[-1].t_s
    transport = ReplayTransport(TRACE, speed=1.0, clock=clock)
    robot = Pioneer(transport, clock=clock, link_timeout_s=100.0)
    try:
        robot.connect()
        deadline = clock.now() + log_s + 5.0
        while not robot.link_lost:  # the reader sees the end of the log as a closed link
            assert clock.now() < deadline
            clock.sleep(0.01)
        assert transport.finished
        pose = robot.pose
        assert pose.x_mm == pytest.approx(3735 * 0.465, abs=0.01)
        assert pose.y_mm == pytest.approx(-1180 * 0.465, abs=0.01)
        assert pose.th_deg == pytest.approx(-534 * 360 / 4096, abs=0.01)
        assert robot.decoder_stats.bad_checksum == 0 and robot.decoder_stats.garbage_bytes == 0
    finally:
        robot.close()
