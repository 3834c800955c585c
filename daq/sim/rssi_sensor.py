"""A simulated serial RSSI sensor: our CRC line protocol over a pty, fed by the channel model.

Every 1/`rate_hz` (simulated) seconds it asks `poses()` for the true TX/RX positions (m) and
antenna pointing (deg), samples the channel (`ChannelWorld.stream`) and writes
`RSSI,<dev_us>,<src_mac>,<seq>,<rssi_dbm>,<noise_dbm>,<chan>*<crc8>\\n`. A packet below the
receiver's sensitivity (or randomly lost) is not heard, so nothing is written for its
sequence number, exactly as a real sensor behaves. `dev_us` is the sensor's own clock: the
simulation clock, offset by `clock_offset_s` and running `clock_drift_ppm` fast, as a real
sensor's crystal since its power-up.
"""

from __future__ import annotations

import math
import threading
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from daq.clock import Clock, RealClock
from daq.protocols.rssi_serial import SensorReading, encode_rssi_line
from daq.sim.channel import ChannelConfigError, ChannelWorld
from daq.transport import Transport, TransportError, open_pty_pair
from daq.yamlsafe import YamlError, read_yaml_file


@dataclass(frozen=True)
class LinkPoses:
    """True poses of both antennas: positions in metres, pointing azimuths in degrees (None = aligned)."""

    tx_xyz: tuple[float, float, float]
    rx_xyz: tuple[float, float, float]
    tx_pointing_deg: float | None = None
    rx_pointing_deg: float | None = None


PoseSource = Callable[[], LinkPoses]


class SimRssiSensor:
    """Writes one line per heard packet to `transport` from a background thread."""

    def __init__(self, world: ChannelWorld, poses: PoseSource, transport: Transport, *, rate_hz: float = 50.0,
                 clock: Clock | None = None, tx_mac: str = "02:00:00:00:00:01", channel: int = 6,
                 noise_dbm: int | None = -95, tx_id: str = "0", clock_offset_s: float = 0.0,
                 clock_drift_ppm: float = 0.0) -> None:
        if rate_hz <= 0:
            raise ValueError(f"rate_hz must be > 0, got {rate_hz}")
        if not -1e5 < clock_drift_ppm < 1e5:
            raise ValueError(f"clock_drift_ppm must be within ±1e5, got {clock_drift_ppm}")
        self.clock_offset_s = clock_offset_s
        self.clock_rate = 1.0 + clock_drift_ppm * 1e-6
        self.world = world
        self.poses = poses
        self.transport = transport
        self.rate_hz = rate_hz
        self.clock = clock or RealClock()
        self.tx_mac = tx_mac
        self.channel = channel
        self.noise_dbm = noise_dbm
        self._stream = world.stream(tx_id=tx_id)
        self._stop = self.clock.event()
        self._thread: threading.Thread | None = None
        self.seq = 0
        self.sent = 0
        self.lost = 0
        self.error: str | None = None

    def step(self) -> bytes | None:
        """Sample once; the line written, or None when the packet was not heard."""
        p = self.poses()
        rssi, _true = self._stream.sample(p.tx_xyz, p.rx_xyz, p.tx_pointing_deg, p.rx_pointing_deg)
        seq = self.seq
        self.seq = (self.seq + 1) & 0xFFFFFFFF
        if math.isnan(rssi):
            self.lost += 1
            return None
        line = encode_rssi_line(SensorReading(self.device_us(self.clock.now()), self.tx_mac, seq,
                                              int(rssi), self.noise_dbm, self.channel))
        self.transport.write(line)
        self.sent += 1
        return line

    def device_us(self, t_s: float) -> int:
        """The sensor's clock (µs) at simulation time `t_s` (s)."""
        return int((self.clock_offset_s + self.clock_rate * t_s) * 1e6)

    def start(self) -> SimRssiSensor:
        self._thread = self.clock.thread(self._run, name="sim-rssi-sensor")
        self._thread.start()
        return self

    def _run(self) -> None:
        period = 1.0 / self.rate_hz
        next_t = self.clock.now()
        while not self._stop.is_set():
            try:
                self.step()
            except (TransportError, OSError) as exc:
                self.error = str(exc)
                return
            next_t += period
            self._stop.wait(max(0.0, next_t - self.clock.now()))

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
            self._thread = None


def static_poses(tx_xyz: Any, rx_xyz: Any) -> PoseSource:
    pose = LinkPoses(tuple(float(v) for v in tx_xyz), tuple(float(v) for v in rx_xyz))  # type: ignore[arg-type]
    return lambda: pose


def serve_from_config(path: str | Path, *, clock: Clock | None = None,
                      start: bool = True) -> tuple[SimRssiSensor, str]:
    """A sensor from a YAML file (`channel:`, `seed:`, `floor_plan:`, `sensor:`) on a new pty.

    `sensor:` keys: `rate_hz` (50), `tx_xyz` ([0, 0, 1.5]), `rx_xyz` ([5, 0, 0.27]), `tx_mac`,
    `channel` (6), `noise_dbm` (-95). Returns the sensor (started unless `start=False`, so a
    reader can open the pty first) and the pty slave path.
    """
    path = Path(path)
    world = ChannelWorld.from_yaml(path)
    try:
        data = read_yaml_file(path, what="channel config") or {}
    except YamlError as exc:
        raise ChannelConfigError(str(exc)) from None
    sensor = data.get("sensor") or {}
    if not isinstance(sensor, dict):
        raise ChannelConfigError(f"{path}: sensor must be a mapping")
    known = {"rate_hz", "tx_xyz", "rx_xyz", "tx_mac", "channel", "noise_dbm"}
    if set(sensor) - known:
        raise ChannelConfigError(f"{path}: unknown sensor keys {sorted(set(sensor) - known)}")
    try:
        poses = static_poses(sensor.get("tx_xyz", [0.0, 0.0, 1.5]), sensor.get("rx_xyz", [5.0, 0.0, 0.27]))
        poses()
        master, slave = open_pty_pair()
        dev = SimRssiSensor(world, poses, master, rate_hz=float(sensor.get("rate_hz", 50.0)), clock=clock,
                            tx_mac=str(sensor.get("tx_mac", "02:00:00:00:00:01")),
                            channel=int(sensor.get("channel", 6)),
                            noise_dbm=None if sensor.get("noise_dbm", -95) is None else int(sensor.get("noise_dbm", -95)))
    except (TypeError, ValueError) as exc:
        raise ChannelConfigError(f"{path}: bad sensor settings: {exc}") from None
    return (dev.start() if start else dev), slave
