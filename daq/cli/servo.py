"""`daq servo`: talk to the antenna servo node (info, set, sweep); JSON on stdout."""

from __future__ import annotations

import json
from pathlib import Path

import click

from daq.devices.servo import CalibrationError, ServoCalibration, ServoController, ServoError

_URL = click.option("--url", required=True,
                    help="Node URL, e.g. /dev/serial/by-id/usb-...?baud=57600 or a pty path.")
_CAL = click.option("--calibration", "calibration_path", default=None,
                    help="calibration/<robot>.yaml with a servo: section, or 'nominal' for the "
                         "0.080 °/µs table; degrees without it use the nominal table and warn.")
_TIMEOUT = click.option("--timeout-s", "--timeout", "timeout_s", type=float, default=5.0, show_default=True,
                        help="Seconds to wait for the node's first HEARTBEAT.")


def _calibration(value: str | None, *, degrees: bool = False) -> ServoCalibration | None:
    if value is None and not degrees:
        return None
    if value is None or value == "nominal":
        click.echo("warning: nominal 0.080 °/µs table (no --calibration): good for simulation, "
                   "measure the real servo (README, Antenna servo firmware)", err=True)
        return ServoCalibration.nominal()
    try:
        return ServoCalibration.load(Path(value))
    except CalibrationError as exc:
        raise click.ClickException(str(exc)) from exc


def _open(url: str, calibration_path: str | None, timeout_s: float, *,
          degrees: bool = False) -> ServoController:
    calibration = _calibration(calibration_path, degrees=degrees)
    from daq.transport import TransportError, open_transport

    if url.startswith(("/", "serial:")) and "baud=" not in url:
        url += ("&" if "?" in url else "?") + "baud=57600"
    try:
        controller = ServoController(open_transport(url), calibration=calibration)
        controller.connect(timeout_s, resume=False)
    except (ServoError, TransportError) as exc:
        raise click.ClickException(str(exc)) from exc
    return controller


@click.group()
def servo() -> None:
    """Antenna servo node: MAVLink 2 over serial at 57 600 baud."""


@servo.command()
@_URL
@_CAL
@_TIMEOUT
def info(url: str, calibration_path: str | None, timeout_s: float) -> None:
    """Print the node's state (status, output pulse, reset cause) as JSON."""
    with _open(url, calibration_path, timeout_s) as node:
        node.wait_until(lambda: node.status.output_us is not None, 0.5)
        click.echo(json.dumps(node.info()))


@servo.command("set")
@_URL
@_CAL
@_TIMEOUT
@click.option("--us", "pulse_us", type=float, default=None, help="Pulse width in µs.")
@click.option("--deg", "angle_deg", type=float, default=None,
              help="Antenna angle in degrees (through --calibration).")
def set_cmd(url: str, calibration_path: str | None, timeout_s: float, pulse_us: float | None,
            angle_deg: float | None) -> None:
    """Move to a pulse or angle; prints the settled output pulse as JSON."""
    if (pulse_us is None) == (angle_deg is None):
        raise click.UsageError("give exactly one of --us or --deg")
    with _open(url, calibration_path, timeout_s, degrees=angle_deg is not None) as node:
        try:
            if angle_deg is not None:
                settled = node.set_angle_deg(angle_deg)
            else:
                assert pulse_us is not None  # exactly one of the two was given
                settled = node.set_pulse_us(pulse_us)
        except (ServoError, CalibrationError) as exc:
            raise click.ClickException(str(exc)) from exc
        click.echo(json.dumps({"output_us": settled, "output_deg": node.output_angle_deg()}))


@servo.command()
@_URL
@_CAL
@_TIMEOUT
@click.option("--from", "start", type=float, required=True, help="First value (deg, or µs with --us).")
@click.option("--to", "stop", type=float, required=True, help="Last value (inclusive).")
@click.option("--step", type=float, required=True, help="Step (same unit).")
@click.option("--us", "in_us", is_flag=True, help="Values are pulses in µs instead of degrees.")
def sweep(url: str, calibration_path: str | None, timeout_s: float, start: float, stop: float,
          step: float, in_us: bool) -> None:
    """Step through angles (or pulses), settling at each; prints one JSON line per step."""
    if step == 0 or (stop - start) * step < 0:
        raise click.UsageError("--step must be non-zero and go from --from towards --to")
    count = int(abs(stop - start) / abs(step) + 1e-9) + 1
    values = [start + i * step for i in range(count)]
    with _open(url, calibration_path, timeout_s, degrees=not in_us) as node:
        for value in values:
            try:
                settled = node.set_pulse_us(value) if in_us else node.set_angle_deg(value)
            except (ServoError, CalibrationError) as exc:
                raise click.ClickException(str(exc)) from exc
            row = {"value": value, "unit": "us" if in_us else "deg", "output_us": settled,
                   "output_deg": node.output_angle_deg()}
            click.echo(json.dumps(row))
