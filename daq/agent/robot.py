"""`AgentRobot`: the campaign's robot seam, driven through a remote agent over signed MAVLink 2."""

from __future__ import annotations

import math
from typing import Any

from daq.agent.client import AgentClient, AgentError
from daq.agent.keys import load_key_file
from daq.campaign.robot import (
    DeviceNotResponding,
    Interrupt,
    Robot,
    RobotError,
    RobotHealth,
    RobotLinkLost,
    RobotPose,
)
from daq.clock import Clock, RealClock
from daq.store.sample import RssiSample

AGENT_SCHEMES = ("mavlink+udp://", "mavlink+tcp://")


def is_agent_url(url: str | None) -> bool:
    """True for `mavlink+udp://host:port` and `mavlink+tcp://host:port`."""
    return url is not None and url.startswith(AGENT_SCHEMES)


class AgentRobot(Robot):
    """A robot whose devices live behind `daq agent serve` on another machine (or process)."""

    def __init__(self, name: str, url: str, key_file: str, *, clock: Clock | None = None,
                 connect_timeout_s: float = 10.0, key: bytes | None = None) -> None:
        self.name = name
        self.url = url
        self.key_file = key_file
        self._key = key  # held in memory when the key file is temporary (already removed)
        self.clock = clock or RealClock()
        self.connect_timeout_s = connect_timeout_s
        self.client: AgentClient | None = None

    def connect(self) -> None:
        try:
            key = self._key if self._key is not None else load_key_file(self.key_file)
            self.client = AgentClient(self.url, key, clock=self.clock)
            self.client.wait_connected(timeout_s=self.connect_timeout_s)
        except (AgentError, OSError) as exc:
            if self.client is not None:
                self.client.close()
                self.client = None
            raise DeviceNotResponding(f"robot {self.name}: agent at {self.url}: {exc}") from exc

    def _client(self) -> AgentClient:
        if self.client is None:
            raise RobotError(f"robot {self.name}: not connected")
        if not self.client.link_ok:
            raise RobotLinkLost(f"robot {self.name}: agent at {self.url} silent")
        return self.client

    def pose(self) -> RobotPose:
        client = self._client()
        x_m, y_m, heading_deg = client.pose
        return RobotPose(x_m, y_m, heading_deg, client.pose_time_s)

    def _run(self, what: str, call: Any) -> Any:
        try:
            return call()
        except AgentError as exc:
            if self.client is not None and not self.client.link_ok:
                raise RobotLinkLost(f"robot {self.name}: {what}: {exc}") from exc
            raise RobotError(f"robot {self.name}: {what}: {exc}") from exc

    def move_to(self, xy_m: tuple[float, float], speed_m_s: float, *,
                interrupt: Interrupt, allow_reverse: bool = True) -> bool:
        client = self._client()
        return bool(self._run(f"move to {list(xy_m)}", lambda: client.go_to(
            xy_m[0], xy_m[1], None, speed_m_s, interrupt=interrupt)))

    def turn_to(self, heading_deg: float, *, interrupt: Interrupt) -> bool:
        client = self._client()
        return bool(self._run(f"turn to {heading_deg:.1f}°", lambda: client.go_to(
            math.nan, math.nan, heading_deg, 0.0, interrupt=interrupt)))

    def point_antenna(self, servo_deg: float) -> float | None:
        client = self._client()
        return self._run(f"antenna to {servo_deg:.1f}°", lambda: client.set_antenna_deg(servo_deg))

    def read_rssi(self) -> list[RssiSample]:
        if self.client is None:
            return []
        return [sample for _step, sample in self.client.take_samples()]

    def health(self) -> RobotHealth:
        client = self.client
        if client is None:
            return RobotHealth(None, False, False, "not connected")
        if not client.link_ok:
            return RobotHealth(client.battery_v, False, False, f"agent {self.url} silent")
        status, text = client.robot_status
        d = client.dialect
        if status == d.MAV_STATE_CRITICAL:
            return RobotHealth(client.battery_v, False, False, text or "a device on the robot is silent")
        return RobotHealth(client.battery_v, True, status == d.MAV_STATE_EMERGENCY, "")

    def recover(self) -> bool:
        # the agent recovers its own devices; here only the link itself can come back
        return self.health().link_ok

    def stop(self) -> None:
        client = self.client
        if client is None:
            return
        try:
            client.stop()
        except Exception:  # a lost link cannot take the stop; the agent's watchdog will
            pass

    def close(self) -> None:
        self.stop()
        if self.client is not None:
            self.client.close()
            self.client = None

    def describe(self) -> dict[str, Any]:
        client = self.client
        return {"name": self.name, "agent_url": self.url,
                "system_id": None if client is None else client.target_system}
