"""Golden check against the reference client: replaying AMRISim's side of the ARIA capture,
our handshake and disconnect send the same packets in the same order as ARIA did."""

from __future__ import annotations

from pathlib import Path

from daq.clock import RealClock
from daq.devices.pioneer import Pioneer
from daq.protocols.p2os import Cmd, Sip, encode_command
from daq.transport.replay import ReplayTransport
from daq.transport.wirelog import read_wire_log

TRACE = Path(__file__).parents[1] / "data" / "p2os" / "aria-amrisim-session.txt"
PULSE = encode_command(Cmd.PULSE)
ENABLE1 = encode_command(Cmd.ENABLE, 1)


def test_handshake_matches_aria_packet_for_packet() -> None:
    c2r = [c.data for c in read_wire_log(TRACE) if c.direction == "C2R"]
    # ARIA's connect up to the application's ENABLE 1. The first packet is SYNC0 (same bytes
    # as PULSE); later PULSEs are keep-alives whose timing differs between runs.
    reference = [c2r[0]] + [p for p in c2r[1:c2r.index(ENABLE1) + 1] if p != PULSE]
    assert len(reference) == 13
    transport = ReplayTransport(TRACE, speed=1.0, clock=RealClock())
    robot = Pioneer(transport)
    robot.connect()
    ours = [transport.written[0]] + [p for p in transport.written[1:] if p != PULSE]
    assert ours == reference
    assert robot.identity is not None and robot.identity.name == "AMRISim"
    assert robot.config is not None and robot.config.trans_vel_max == 3000
    robot.wait_for(Sip, timeout_s=1.0)
    robot.close()
    tail = [p for p in transport.written[-4:]]
    assert tail == [encode_command(Cmd.VEL, 0), encode_command(Cmd.RVEL, 0),
                    encode_command(Cmd.ENABLE, 0), c2r[-1]]
    assert c2r[-2:] == tail[-2:]  # ENABLE 0, CLOSE int 1 as ARIA ends
