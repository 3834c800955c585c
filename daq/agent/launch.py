"""Campaign runs whose robots are reached through agents.

A robot whose base URL is `mavlink+udp://…` or `mavlink+tcp://…` (with `key_file`) is driven
through that agent. With `--sim --agents`, every simulated robot is served by its own
`daq agent serve` process on loopback, over the devices the simulated world serves, so the whole
two-machine path (supervisor, signed MAVLink 2, agent, drivers, devices) runs on one machine.
"""

from __future__ import annotations

import dataclasses
import os
import signal
import subprocess
import sys
import tempfile
from pathlib import Path
from typing import Any

import yaml

from daq.agent.keys import generate_key_file, load_key_file
from daq.agent.robot import AgentRobot
from daq.campaign.launch import RobotFactory, local_robots
from daq.campaign.robot import DeviceNotResponding, Robot
from daq.campaign.spec import CampaignSpec, RobotSpec
from daq.clock import Clock

AGENT_START_TIMEOUT_S = 60.0


class AgentLauncher:
    """Builds a run's robots (a `RobotFactory`) and owns the agent processes it started."""

    def __init__(self, *, sim_agents: bool = False, workdir: str | Path | None = None) -> None:
        self.sim_agents = sim_agents
        # agent processes reach simulated devices over TCP/pty: the world then runs in real time
        self.serves_agents = sim_agents
        self._tmp: tempfile.TemporaryDirectory[str] | None = None
        if workdir is None:
            self._tmp = tempfile.TemporaryDirectory(prefix="daq-agents-")
            self.workdir = Path(self._tmp.name)
        else:
            self.workdir = Path(workdir)
        self.processes: dict[str, subprocess.Popen[str]] = {}

    def __call__(self, spec: CampaignSpec, clock: Clock, urls: dict[str, dict[str, str]] | None,
                 start_poses: dict[str, tuple[float, float, float]]) -> dict[str, Robot]:
        robots: dict[str, Robot] = {}
        local_names: list[str] = []
        for name, robot in spec.robots.items():
            if urls is None and robot.agent_key_file is not None:
                assert robot.base_url is not None
                robots[name] = AgentRobot(name, robot.base_url, robot.agent_key_file, clock=clock)
            elif urls is not None and self.sim_agents:
                url, key = self._start_agent(spec, robot, urls.get(name, {}), start_poses.get(name),
                                             clock.time_scale, system_id=len(self.processes) + 1)
                robots[name] = AgentRobot(name, url, f"<temporary key of {name}>", clock=clock, key=key)
            else:
                local_names.append(name)
        if local_names:
            robots.update(local_robots(spec, clock, urls, start_poses, names=local_names))
        return {name: robots[name] for name in spec.robots}

    @property
    def factory(self) -> RobotFactory:
        return self

    def _start_agent(self, spec: CampaignSpec, robot: RobotSpec, devices: dict[str, str],
                     pose: tuple[float, float, float] | None, time_scale: float,
                     system_id: int) -> tuple[str, bytes]:
        key = self.workdir / f"{robot.name}.key"
        if not key.exists():
            generate_key_file(key)
        secret = load_key_file(key)
        x_m, y_m, heading_deg = pose if pose is not None else (*robot.start_xy_m, robot.start_heading_deg)
        section: dict[str, Any] = {
            "name": robot.name, "role": robot.role,
            "base": {"url": devices["base"]},
            "start_pose": {"x_m": x_m, "y_m": y_m, "heading_deg": heading_deg},
            "antenna": dataclasses.asdict(robot.antenna),
        }
        if robot.servo is not None and devices.get("servo"):
            section["servo"] = {**dataclasses.asdict(robot.servo), "url": devices["servo"]}
        if devices.get("rssi"):
            section["rssi"] = {"source": "serial", "url": devices["rssi"]}
        if robot.calibration is not None:
            section["calibration"] = robot.calibration
        config = self.workdir / f"{robot.name}-agent.yaml"
        config.write_text(yaml.safe_dump({"system_id": system_id, "listen": "udp:127.0.0.1:0",
                                          "key_file": key.name, "robot": section}, sort_keys=False))
        log_path = self.workdir / f"{robot.name}-agent.log"
        # stdin is a pipe only this process holds: when it dies, even by kill -9, the agent
        # reads EOF and stops (its own session keeps it out of our terminal's Ctrl-C)
        with open(log_path, "w") as log_file:
            proc = subprocess.Popen(
                [sys.executable, "-m", "daq.cli", "agent", "serve", "--config", str(config),
                 "--time-scale", repr(time_scale), "--exit-on-stdin-eof"],
                stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=log_file, text=True,
                start_new_session=True)
        self.processes[robot.name] = proc
        assert proc.stdout is not None
        line = _read_line(proc, AGENT_START_TIMEOUT_S)
        key.unlink(missing_ok=True)  # the agent has read it (or failed); both ends keep it in memory
        if not line.startswith("listening on "):
            raise DeviceNotResponding(f"robot {robot.name}: its agent did not start: "
                                      f"{line or log_path.read_text().strip()[-500:]}")
        scheme, host, port = line.removeprefix("listening on ").split(":")
        return f"mavlink+{scheme}://{host}:{port}?system_id={system_id}", secret

    def close(self) -> None:
        """Stop every agent this launcher started (each stops its robot on the way out)."""
        for proc in self.processes.values():
            if proc.poll() is None:
                proc.send_signal(signal.SIGTERM)
        for proc in self.processes.values():
            try:
                proc.wait(timeout=15)
            except subprocess.TimeoutExpired:
                os.killpg(proc.pid, signal.SIGKILL)
                proc.wait(timeout=5)
            for pipe in (proc.stdin, proc.stdout):
                if pipe is not None:
                    pipe.close()
        self.processes.clear()
        if self._tmp is not None:
            self._tmp.cleanup()
            self._tmp = None

    def __enter__(self) -> AgentLauncher:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def _read_line(proc: subprocess.Popen[str], timeout_s: float) -> str:
    """The first stdout line of `proc` within `timeout_s` ('' if it exits or times out)."""
    import selectors

    assert proc.stdout is not None
    with selectors.DefaultSelector() as sel:
        sel.register(proc.stdout, selectors.EVENT_READ)
        if not sel.select(timeout=timeout_s):
            return ""
    return proc.stdout.readline().strip()
