"""A simulated P3-AT served in this process on virtual time (or, for the one test of a TCP link,
in its own process at a time scale), and the truths its errors imply."""

from __future__ import annotations

import dataclasses
import multiprocessing
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import yaml

from daq.clock import RealClock, VirtualClock
from daq.sim.pioneer import (
    GYRO_LSB_DEG_S,
    NOMINAL_TRACK_MM,
    PioneerErrors,
    PioneerModel,
    PioneerSimServer,
)

GYRO_SCALER = 1.626


@dataclass(frozen=True)
class Truth:
    """What a perfect calibration would find for a set of injected errors."""

    distance_scale: float
    wheel_ratio: float
    wheelbase_mm: float
    gyro_scale_ccw: float
    gyro_scale_cw: float
    gyro_bias_counts: float


def truth_of(e: PioneerErrors) -> Truth:
    return Truth(
        distance_scale=(e.left_wheel_scale + e.right_wheel_scale) / 2.0 / e.ticks_mm_scale,
        wheel_ratio=e.right_wheel_scale / e.left_wheel_scale,
        wheelbase_mm=NOMINAL_TRACK_MM * e.wheelbase_scale,
        gyro_scale_ccw=GYRO_SCALER * e.gyro_scale_ccw,
        gyro_scale_cw=GYRO_SCALER * e.gyro_scale_cw,
        gyro_bias_counts=512.0 - e.gyro_bias_deg_s / GYRO_LSB_DEG_S,
    )


# Systematic errors from the calibration spec's ranges (§11.1), with dithering gyro noise.
SPEC_ERRORS = PioneerErrors(
    left_wheel_scale=0.986, right_wheel_scale=1.006, wheelbase_scale=1.06, ticks_mm_scale=1.018,
    gyro_bias_deg_s=2.4, gyro_scale_cw=1.024, gyro_scale_ccw=0.975, gyro_noise_deg_s=0.5,
)


def write_errors(errors: PioneerErrors, path: Path) -> Path:
    """`errors` as an errors file (`daq sim pioneer --errors`, `daq calibrate --sim-errors`):
    the fields that differ from a perfect robot."""
    defaults = PioneerErrors()
    path.write_text(yaml.safe_dump({f.name: getattr(errors, f.name) for f in dataclasses.fields(errors)
                                    if getattr(errors, f.name) != getattr(defaults, f.name)}))
    return path


def _serve_child(errors: dict[str, Any], seed: int, gyro: bool, time_scale: float, conn: Any) -> None:
    model = PioneerModel(errors=PioneerErrors(**errors), seed=seed, gyro=gyro, physics_dt_s=0.025)
    server = PioneerSimServer(model, clock=RealClock(time_scale))
    host, port = server.serve_tcp("127.0.0.1", 0)
    conn.send(f"socket://{host}:{port}")
    try:
        conn.recv()  # until the test says stop, or the pipe closes
    except EOFError:
        pass
    finally:
        server.stop()


@contextmanager
def served_process(errors: PioneerErrors, *, seed: int = 1, gyro: bool = True,
                   time_scale: float = 1.0) -> Iterator[str]:
    """A simulator in its own process on real time (× `time_scale`), on a free TCP port; yields
    its socket:// URL. Only for what needs a TCP link; everything else uses `served`."""
    ctx = multiprocessing.get_context("spawn")
    parent, child = ctx.Pipe()
    proc = ctx.Process(target=_serve_child, args=(dataclasses.asdict(errors), seed, gyro, time_scale, child),
                       daemon=True)
    proc.start()
    try:
        if not parent.poll(60.0):
            raise RuntimeError("the simulator process did not start within 60 s")
        yield parent.recv()
    finally:
        try:
            parent.send("stop")
        except (BrokenPipeError, OSError):
            pass
        proc.join(10.0)
        if proc.is_alive():
            proc.terminate()
            proc.join(5.0)


@contextmanager
def served(errors: PioneerErrors, *, seed: int = 1) -> Iterator[tuple[PioneerSimServer, str, VirtualClock]]:
    """A simulator in this process on a new VirtualClock; yields (server, inproc:// URL, clock).

    Open the robot on that clock (`open_robot(url, clock)`). The calling thread takes part in the
    simulation from its first wait on the clock until the end, when the server stops and it leaves.
    """
    clock = VirtualClock()
    model = PioneerModel(errors=errors, seed=seed, physics_dt_s=0.025)
    server = PioneerSimServer(model, clock=clock)
    try:
        yield server, server.serve_inproc(), clock
    finally:
        server.stop()
        clock.detach()
