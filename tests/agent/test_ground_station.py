"""A plain pymavlink ground station (common dialect, no key) sees the agent; its commands are denied."""

from __future__ import annotations

import time

from pymavlink import mavutil


def test_plain_mavutil_sees_heartbeat_and_position_and_cannot_command(served_agent, backend) -> None:
    agent, url = served_agent
    scheme, _, address = url.removeprefix("mavlink+").partition("://")
    conn_url = f"udpout:{address}" if scheme == "udp" else f"tcp:{address}"
    gcs = mavutil.mavlink_connection(conn_url, source_system=250, dialect="common")
    try:
        seen: dict[str, object] = {}
        deadline = time.monotonic() + 8.0
        while time.monotonic() < deadline and not {"HEARTBEAT", "LOCAL_POSITION_NED", "ATTITUDE",
                                                     "SYS_STATUS"} <= set(seen):
            gcs.mav.heartbeat_send(mavutil.mavlink.MAV_TYPE_GCS, mavutil.mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)
            msg = gcs.recv_match(blocking=True, timeout=0.5)
            if msg is not None:
                seen[msg.get_type()] = msg
        heartbeat = seen["HEARTBEAT"]
        assert heartbeat.type == mavutil.mavlink.MAV_TYPE_GROUND_ROVER  # type: ignore[attr-defined]
        assert heartbeat.get_srcSystem() == 7  # type: ignore[attr-defined]
        assert "LOCAL_POSITION_NED" in seen and "SYS_STATUS" in seen
        # an unsigned command from the ground station is refused and moves nothing
        gcs.mav.command_long_send(7, 0, mavutil.mavlink.MAV_CMD_DO_PAUSE_CONTINUE, 0, 0, 0, 0, 0, 0, 0, 0)
        ack = gcs.recv_match(type="COMMAND_ACK", blocking=True, timeout=5.0)
        assert ack is not None and ack.result == mavutil.mavlink.MAV_RESULT_DENIED
    finally:
        gcs.close()
    assert backend.calls == [] and backend.stops == 0
    assert agent.counts["rejected_unsigned"] >= 1
