"""Simulated devices of a campaign (`--sim`).

The world holds the physical state all simulated devices share: one Pioneer model per robot
(P2OS), one servo node model per robot with a servo (MAVLink 2), and for the RX robot a serial
RSSI sensor (our line protocol) whose samples come from the channel model with the campaign's
floor plan, at the robots' *true* poses and antenna pointing. The runner reaches all of them
only through the real drivers over byte pipes.

`SimulatedWorld(spec, clock=VirtualClock()).start(inproc=True)` serves every device on
`inproc://` pipes in this process, on virtual time: what `daq campaign run --sim` does. A world
served over TCP and a pty in a separate real-time process (`WorldProcess`) is what agents
(`--sim --agents`) connect to. Run it as `python -m daq.campaign.simulate CAMPAIGN.yaml [--time-scale X] [--seed N]
[--start-poses JSON]`: it prints one JSON line `{"robots": {name: {"base": url, "servo": url,
"rssi": url}}}` and serves until its stdin closes or it receives SIGTERM/SIGINT.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import signal
import subprocess
import sys
import threading
from pathlib import Path
from typing import Any

from daq.campaign.robots import servo_table
from daq.campaign.spec import CampaignSpec, load_campaign, parse_campaign
from daq.clock import Clock, RealClock

WORLD_START_TIMEOUT_S = 30.0


def _pattern(antenna: Any) -> Any:
    from daq.sim.channel_antenna import AntennaPattern

    if antenna.beamwidth_deg >= 360:
        return AntennaPattern.omni(antenna.gain_dbi)
    return AntennaPattern.directional(gain_dbi=antenna.gain_dbi,
                                      hpbw_h_deg=antenna.beamwidth_deg)


class SimulatedWorld:
    """The simulated devices of one campaign, in this process, sharing physical state."""

    def __init__(self, spec: CampaignSpec, *, time_scale: float = 1.0, seed: int | None = None,
                 start_poses: dict[str, tuple[float, float, float]] | None = None,
                 clock: Clock | None = None) -> None:
        self.spec = spec
        self.clock: Clock = clock if clock is not None else RealClock(time_scale)
        self.seed = spec.sim.seed if seed is None else seed
        self.start_poses = dict(start_poses or {})
        self.pioneers: dict[str, Any] = {}
        self.servos: dict[str, tuple[Any, Any]] = {}  # name -> (server, calibration)
        self.sensor: Any = None
        self._sensor_master: Any = None
        self._sensor_line: Any = None
        self.urls: dict[str, dict[str, str]] = {}

    def _true_pose(self, name: str) -> tuple[float, float, float]:
        server = self.pioneers[name]
        with server.lock:
            x_mm, y_mm, th_deg = server.model.true_pose
        return x_mm / 1000.0, y_mm / 1000.0, th_deg

    def _servo_deg(self, name: str) -> float:
        """Antenna azimuth relative to the robot's heading: mounting yaw + servo angle."""
        robot = self.spec.robots[name]
        mount = robot.servo.mount_yaw_deg if robot.servo is not None else 0.0
        if name not in self.servos:
            return mount
        server, table = self.servos[name]
        with server.lock:
            pulse = server.model.last_pulse_us
        if not pulse:
            return mount
        lo, hi = table.points[0][0], table.points[-1][0]
        return mount + float(table.deg_for_us(min(max(pulse, lo), hi)))

    def link_poses(self) -> Any:
        """True TX/RX antenna positions (m) and pointing azimuths (degrees) right now."""
        from daq.sim.rssi_sensor import LinkPoses

        spec = self.spec
        rx = spec.rx_robot
        x, y, th = self._true_pose(rx.name)
        rx_point = None if rx.antenna.beamwidth_deg >= 360 else th + self._servo_deg(rx.name)
        tx_robot = spec.tx_robot
        if tx_robot is not None:
            tx_x, tx_y, tx_th = self._true_pose(tx_robot.name)
            tx_xyz = (tx_x, tx_y, tx_robot.antenna.height_m)
            tx_point = (None if tx_robot.antenna.beamwidth_deg >= 360
                        else tx_th + self._servo_deg(tx_robot.name))
        else:
            assert spec.transmitter is not None
            tx_xyz = (*spec.transmitter.position_m, spec.transmitter.antenna.height_m)
            tx_point = None
        return LinkPoses(tx_xyz, (x, y, rx.antenna.height_m), tx_point, rx_point)

    def start(self, *, inproc: bool = False) -> dict[str, dict[str, str]]:
        """Start every simulated device; returns robot -> {"base", "servo", "rssi"} URLs
        (`inproc://` pipes on this world's clock when `inproc`, else TCP ports and a pty)."""
        from daq.sim.channel import ChannelParams, ChannelWorld
        from daq.sim.pioneer import PioneerModel, PioneerSimServer
        from daq.sim.rssi_sensor import SimRssiSensor
        from daq.sim.servo import serve_servo_model
        from daq.transport import Transport, open_pty_pair

        spec = self.spec
        for i, (name, robot) in enumerate(spec.robots.items()):
            x, y, heading = self.start_poses.get(
                name, (*robot.start_xy_m, robot.start_heading_deg))
            model = PioneerModel(name=name, seed=self.seed * 100 + i,
                                 start_pose=(x * 1000.0, y * 1000.0, heading))
            server = PioneerSimServer(model, clock=self.clock)
            if inproc:
                server.serve_inproc()
            else:
                server.serve_tcp("127.0.0.1", 0)
            self.pioneers[name] = server
            self.urls[name] = {"base": server.url()}
            if robot.servo is not None:
                servo_server, url = (serve_servo_model(clock=self.clock, inproc=True) if inproc
                                     else serve_servo_model(clock=self.clock, tcp_port=0))
                self.servos[name] = (servo_server, servo_table(robot))
                self.urls[name]["servo"] = url
        params = ChannelParams.from_mapping(spec.sim.channel, source=f"{spec.source}: sim.channel")
        if "antennas" not in spec.sim.channel:
            if spec.tx_robot is not None:
                tx_antenna = spec.tx_robot.antenna
            else:
                assert spec.transmitter is not None  # a campaign has a TX robot or a transmitter
                tx_antenna = spec.transmitter.antenna
            params = dataclasses.replace(params, tx_antenna=_pattern(tx_antenna),
                                         rx_antenna=_pattern(spec.rx_robot.antenna))
        params = dataclasses.replace(params, carrier_mhz=spec.frequency_mhz)
        world = ChannelWorld(params, spec.floor_plan, self.seed)
        master: Transport
        if inproc:
            from daq.transport.inproc import serial_line

            slave, master, self._sensor_line = serial_line(self.clock)
        else:
            master, slave = open_pty_pair()
        self._sensor_master = master
        channel = _wlan_channel(spec.frequency_mhz)
        self.sensor = SimRssiSensor(world, self.link_poses, master,
                                    rate_hz=spec.measurement.sample_rate_hz, clock=self.clock,
                                    channel=channel).start()
        self.urls[spec.rx_robot.name]["rssi"] = slave
        return self.urls

    def failures(self) -> list[str]:
        """Simulated devices whose server stopped on an error (a vanished listener, say why)."""
        out = []
        servers = [(f"{name} base", s) for name, s in self.pioneers.items()]
        servers += [(f"{name} servo", s) for name, (s, _) in self.servos.items()]
        for label, server in servers:
            error = getattr(server, "error", None)
            if error is not None:
                out.append(f"{label} simulator stopped: {type(error).__name__}: {error}")
        return out

    def stop(self) -> None:
        if self.sensor is not None:
            self.sensor.stop()
            self.sensor = None
        if self._sensor_master is not None:
            try:
                self._sensor_master.close()
            except OSError:
                pass
            self._sensor_master = None
        if self._sensor_line is not None:
            self._sensor_line.close()
            self._sensor_line = None
        for server, _ in self.servos.values():
            server.stop()
        for server in self.pioneers.values():
            server.stop()
        self.servos.clear()
        self.pioneers.clear()

    def snapshot(self) -> dict[str, Any]:
        """True poses (m, m, degrees) of every robot, for tests and reports."""
        return {name: self._true_pose(name) for name in self.pioneers}


def _wlan_channel(frequency_mhz: float) -> int:
    """802.11 channel number of a centre frequency (2.4 GHz band 1-13, 5 GHz)."""
    if 2400 <= frequency_mhz < 2484:
        return int(round((frequency_mhz - 2407) / 5))
    if frequency_mhz == 2484:
        return 14
    return int(round((frequency_mhz - 5000) / 5))


class WorldProcess:
    """The world in a child process; `urls` once it is up. Use as a context manager."""

    def __init__(self, campaign_file: str | Path, *, time_scale: float, seed: int | None = None,
                 start_poses: dict[str, tuple[float, float, float]] | None = None,
                 campaign_text: str | None = None, base_dir: str | Path | None = None) -> None:
        args = [sys.executable, "-m", "daq.campaign.simulate", str(campaign_file),
                "--time-scale", repr(float(time_scale))]
        if seed is not None:
            args += ["--seed", str(seed)]
        if start_poses:
            args += ["--start-poses", json.dumps(start_poses)]
        if base_dir is not None:
            args += ["--base-dir", str(base_dir)]
        self._text = campaign_text
        self.args = args
        self.proc: subprocess.Popen[bytes] | None = None
        self.urls: dict[str, dict[str, str]] = {}

    def start(self) -> dict[str, dict[str, str]]:
        stdin_text = self._text
        args = self.args if stdin_text is None else [*self.args, "--campaign-from-stdin-line"]
        self.proc = subprocess.Popen(args, stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                                     stderr=subprocess.PIPE)
        assert self.proc.stdin is not None and self.proc.stdout is not None
        if stdin_text is not None:
            self.proc.stdin.write(json.dumps(stdin_text).encode() + b"\n")
            self.proc.stdin.flush()
        line = _readline(self.proc, WORLD_START_TIMEOUT_S)
        if not line:
            err = self.proc.stderr.read().decode(errors="replace") if self.proc.stderr else ""
            self.stop()
            raise RuntimeError(f"the simulated devices did not start: {err.strip()[-2000:]}")
        self.urls = json.loads(line)["robots"]
        return self.urls

    def stop(self) -> None:
        proc = self.proc
        if proc is None:
            return
        self.proc = None
        try:
            if proc.stdin is not None:
                proc.stdin.close()
        except OSError:
            pass
        try:
            proc.wait(timeout=5.0)
        except subprocess.TimeoutExpired:
            proc.terminate()
            try:
                proc.wait(timeout=5.0)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()
        for stream in (proc.stdout, proc.stderr):
            if stream is not None:
                stream.close()

    def __enter__(self) -> WorldProcess:
        self.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()


def _readline(proc: subprocess.Popen[bytes], timeout_s: float) -> bytes:
    out: list[bytes] = []

    def read() -> None:
        assert proc.stdout is not None
        out.append(proc.stdout.readline())

    reader = threading.Thread(target=read, daemon=True)
    reader.start()
    reader.join(timeout_s)
    return out[0].strip() if out else b""


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m daq.campaign.simulate",
                                     description="Serve the simulated devices of a campaign.")
    parser.add_argument("campaign")
    parser.add_argument("--time-scale", type=float, default=1.0)
    parser.add_argument("--seed", type=int, default=None)
    parser.add_argument("--start-poses", default=None,
                        help='JSON {"robot": [x_m, y_m, heading_deg]} overriding start poses')
    parser.add_argument("--base-dir", default=None)
    parser.add_argument("--campaign-from-stdin-line", action="store_true",
                        help="read the campaign YAML as one JSON string line on stdin")
    ns = parser.parse_args(argv)
    if ns.campaign_from_stdin_line:
        text = json.loads(sys.stdin.readline())
        spec = parse_campaign(text, source=ns.campaign, base_dir=ns.base_dir)
    else:
        spec = load_campaign(ns.campaign)
    poses = {k: (float(v[0]), float(v[1]), float(v[2]))
             for k, v in json.loads(ns.start_poses or "{}").items()}
    world = SimulatedWorld(spec, time_scale=ns.time_scale, seed=ns.seed, start_poses=poses)
    done = threading.Event()
    for sig in (signal.SIGTERM, signal.SIGINT):
        signal.signal(sig, lambda *_: done.set())
    try:
        urls = world.start()
        sys.stdout.write(json.dumps({"robots": urls, "pid": os.getpid()}) + "\n")
        sys.stdout.flush()

        def wait_stdin() -> None:
            sys.stdin.read()  # returns at EOF: the parent closed our stdin or died
            done.set()

        threading.Thread(target=wait_stdin, daemon=True).start()
        while not done.wait(0.5):
            failed = world.failures()
            if failed:  # end the world loudly rather than serve with a device gone
                sys.stderr.write("simulated world: " + "; ".join(failed) + "\n")
                return 1
    finally:
        world.stop()
    return 0


if __name__ == "__main__":
    sys.exit(main())
