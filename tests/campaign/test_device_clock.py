"""The device-clock fit is applied once: a sensor whose own clock is offset and drifts writes its
samples over a serial line; the campaign's reader part (`RssiPart`, the reader boundary) and the
run engine journal them, and the exported `t_s` of every sample is the run-clock time it was
captured at (applied twice, or not at all, it would be off by the offset)."""

from __future__ import annotations

import math
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from daq.campaign.robots import RssiPart
from daq.campaign.runner import RunEngine
from daq.campaign.spec import parse_campaign
from daq.clock import VirtualClock
from daq.sim.channel import ChannelParams, ChannelWorld
from daq.sim.rssi_sensor import LinkPoses, SimRssiSensor
from daq.store.export import journal_table
from daq.store.journal import read_journal
from daq.store.sample import RssiSample
from daq.transport.inproc import serial_line

OFFSET_S = 7200.0  # the sensor was powered two hours before the run clock's zero
DRIFT_PPM = 150.0  # and its crystal runs fast

STOPS = """\
campaign: device-clock
floor_plan: {bounds_m: [0, 0, 8, 4]}
transmitter: {id: ap, position_m: [1, 1], antenna: {height_m: 1.5}}
robots:
  rx1: {role: rx, start_pose: {x_m: 2.0, y_m: 2.0}}
measurement: {mode: stop, spacing_wavelengths: 8, packets_per_stop: 40, dwell_s: 0.5,
              sample_rate_hz: 20}
plan:
  kind: survey
  speed_m_s: 0.5
  routes:
    - {name: a, points_m: [[2.0, 2.0], [5.0, 2.0]]}
"""


@pytest.fixture
def sensor_line(monkeypatch: pytest.MonkeyPatch) -> Iterator[tuple[VirtualClock, SimRssiSensor, RssiPart, dict[int, float]]]:
    clock = VirtualClock()
    url, device_end, listener = serial_line(clock)
    world = ChannelWorld(ChannelParams(shadowing_sigma_db=0.0, nakagami_m=None), seed=2)
    sensor = SimRssiSensor(world, lambda: LinkPoses((1.0, 1.0, 1.5), (3.0, 2.0, 0.3)), device_end,
                           rate_hz=20.0, clock=clock, clock_offset_s=OFFSET_S,
                           clock_drift_ppm=DRIFT_PPM)
    captured: dict[int, float] = {}  # seq -> run-clock time of the capture
    step: Callable[[], bytes | None] = sensor.step

    def stamped_step() -> bytes | None:
        captured[sensor.seq] = clock.now()
        return step()

    monkeypatch.setattr(sensor, "step", stamped_step)
    part = RssiPart(f"serial:{url}", clock)
    sensor.start()
    try:
        yield clock, sensor, part, captured
    finally:
        sensor.stop()
        part.close()
        device_end.close()
        listener.close()
        clock.detach()


def test_samples_are_stamped_with_the_capture_time_on_the_run_clock(
        sensor_line: tuple[VirtualClock, SimRssiSensor, RssiPart, dict[int, float]],
        kinematic_robot: type[Any], tmp_path: Path) -> None:
    clock, sensor, part, captured = sensor_line

    class SensorRobot(kinematic_robot):  # type: ignore[misc,valid-type]
        """Kinematic motion; RSSI from the real reader part on the simulated serial sensor."""

        def read_rssi(self) -> list[RssiSample]:
            return part.read()

    spec = parse_campaign(STOPS, source="device-clock.yaml")
    robot = SensorRobot("rx1", clock, (2.0, 2.0))
    engine = RunEngine(spec, {"rx1": robot}, runs_root=tmp_path, clock=clock,
                       handle_signals=False, progress=None)
    result = engine.run()
    assert result.exit_status == "success", result.reason
    journal = read_journal(result.run_dir)
    clock0 = float(journal.start["clock_s"])
    table = journal_table(result.run_dir)
    heard = table[table["rssi_dbm"].notna()]
    assert len(heard) == len(table) >= 3 * 40  # every stop's packets heard and recorded
    truth = np.array([captured[int(seq)] - clock0 for seq in heard["seq"]])
    error_s = heard["t_s"].to_numpy() - truth
    # the in-process line has no transmission delay, so the fit's lower envelope is the capture
    # time itself, offset and drift (150 ppm: 1.5 ms per 10 s if the slope were not fitted)
    # included: within 2 ms, against 7200 s if fitted twice or not at all
    assert np.all(np.abs(error_s) < 0.002), f"worst {np.abs(error_s).max():.4f} s"
    # samples of one stop keep the sensor's 50 ms spacing (one fit per sample, not per read)
    spacing = np.diff(heard[heard["step_id"] == heard["step_id"].iloc[-1]]["t_s"].to_numpy())
    assert np.allclose(spacing, 0.05, atol=0.002)
    assert sensor.sent >= len(heard) and math.isclose(sensor.clock_rate, 1.00015)
