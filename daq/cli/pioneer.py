"""`daq pioneer ...`: talk to a Pioneer 3-AT (real, MobileSim/AMRISim or ours) by URL."""

from __future__ import annotations

import dataclasses
import json
import sys
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from typing import Any, TypeVar

import click

from daq.clock import RealClock
from daq.devices.pioneer import HEADING_DONE_DEG, MOVE_DONE_MM, Pioneer, PioneerError, Pose
from daq.protocols.p2os import ConfigPacket, Sip
from daq.transport import TransportError

F = TypeVar("F", bound=Callable[..., Any])

URL_HELP = ("socket://host:port (MobileSim/AMRISim: socket://127.0.0.1:8101), a serial device "
            "such as /dev/ttyUSB0?baud=9600, or replay:FILE of a wire log")


def link_options(func: F) -> F:
    """--url, --time-scale, --record and --subclass, shared by every command."""
    func = click.option("--subclass", "subclasses", multiple=True,
                        help="Accept this SYNC2 subclass (repeatable; default p3at, p3at-sh).")(func)
    func = click.option("--record", type=click.Path(dir_okay=False),
                        help="Append every byte sent and received to this wire log.")(func)
    func = click.option("--time-scale", type=float, default=1.0, show_default=True,
                        help="Simulated seconds per real second (match `daq sim pioneer`).")(func)
    func = click.option("--url", required=True, help=URL_HELP)(func)
    return func


@contextmanager
def robot_on(url: str, time_scale: float, record: str | None, subclasses: tuple[str, ...],
             *, enable: bool = True) -> Iterator[Pioneer]:
    """Connect, yield the robot, and always stop and close it (also on Ctrl-C)."""
    if time_scale <= 0:
        raise click.BadParameter(f"must be > 0, got {time_scale}", param_hint="--time-scale")
    kwargs: dict[str, Any] = {"clock": RealClock(time_scale), "enable_on_connect": enable}
    if subclasses:
        kwargs["subclasses"] = tuple(subclasses)
    try:
        robot = Pioneer.open(url, record=record, **kwargs)
    except (PioneerError, TransportError) as exc:
        raise click.ClickException(str(exc)) from exc
    try:
        with robot:
            yield robot
    except (PioneerError, TransportError) as exc:
        raise click.ClickException(str(exc)) from exc


def pose_json(pose: Pose) -> dict[str, float]:
    return {"x_mm": round(pose.x_mm, 1), "y_mm": round(pose.y_mm, 1), "th_deg": round(pose.th_deg, 2)}


def config_json(config: ConfigPacket | None) -> dict[str, Any] | None:
    if config is None:
        return None
    return {f.name: getattr(config, f.name) for f in dataclasses.fields(config) if f.name != "field_count"}


def sip_fields(sip: Sip, robot: Pioneer) -> dict[str, Any]:
    """The live SIP fields with units, plus the driver's unwrapped pose."""
    return {
        **pose_json(robot.pose),
        "left_vel_mm_s": sip.left_vel_mm_s,
        "right_vel_mm_s": sip.right_vel_mm_s,
        "rotvel_deg_s": sip.rotvel_deg_s,
        "battery_v": robot.battery_v,
        "motors_enabled": sip.motors_enabled,
        "left_stall": sip.left_stall,
        "right_stall": sip.right_stall,
        "front_bumpers": sip.front_bumpers,
        "rear_bumpers": sip.rear_bumpers,
        "stop_button": sip.stop_button,
        "flags": f"0x{sip.flags:04x}",
        "compass_deg": sip.compass_deg,
        "sonar_readings": len(sip.sonar),
        "moving": sip.packet_type == 0x33,
        "bad_checksums": robot.decoder_stats.bad_checksum,
    }


@click.group("pioneer")
def pioneer() -> None:
    """Pioneer 3-AT base over P2OS/ARCOS: info, drive, rotate, monitor."""


@pioneer.command("info")
@link_options
def info(url: str, time_scale: float, record: str | None, subclasses: tuple[str, ...]) -> None:
    """Print one JSON object: identity, CONFIGpac fields, pose and battery."""
    with robot_on(url, time_scale, record, subclasses, enable=False) as robot:
        if robot.latest_sip is None:
            robot.wait_for(Sip, timeout_s=robot.link_timeout_s)
        ident = robot.identity
        assert ident is not None
        cfg = robot.config
        out = {
            "name": ident.name,
            "type": cfg.robot_type if cfg else ident.robot_class,
            "subtype": cfg.subtype if cfg else ident.subclass,
            "serial": cfg.serial_num if cfg else None,
            "config": config_json(cfg),
            "pose": pose_json(robot.pose),
            "battery_v": robot.battery_v,
            "dist_conv_factor": robot.dist_conv_factor,
            "url": url,
        }
    click.echo(json.dumps(out))


@pioneer.command("drive")
@link_options
@click.option("--distance-mm", type=float, required=True, help="Distance to drive, mm (negative: back).")
@click.option("--speed-mm-s", type=float, default=300.0, show_default=True, help="Top speed, mm/s.")
@click.option("--tolerance-mm", type=float, default=MOVE_DONE_MM, show_default=True,
              help="Done when the robot stops within this of the target, mm (ARIA's default).")
def drive(url: str, time_scale: float, record: str | None, subclasses: tuple[str, ...],
          distance_mm: float, speed_mm_s: float, tolerance_mm: float) -> None:
    """Drive straight, stop, print the final pose and what was left to go as JSON
    (x_mm, y_mm, th_deg, residual_mm; + residual: short of the target)."""
    if speed_mm_s <= 0:
        raise click.BadParameter(f"must be > 0, got {speed_mm_s}", param_hint="--speed-mm-s")
    if tolerance_mm <= 0:
        raise click.BadParameter(f"must be > 0, got {tolerance_mm}", param_hint="--tolerance-mm")
    with robot_on(url, time_scale, record, subclasses) as robot:
        pose = robot.drive_distance(distance_mm, speed_mm_s, tolerance_mm)
        residual_mm = robot.last_residual_mm
    click.echo(json.dumps({**pose_json(pose), "residual_mm": residual_mm}))


@pioneer.command("rotate")
@link_options
@click.option("--deg", "delta_deg", type=float, required=True, help="Turn by this many degrees (+ CCW).")
@click.option("--rot-speed-deg-s", type=float, default=30.0, show_default=True, help="Top turn rate, deg/s.")
@click.option("--tolerance-deg", type=float, default=HEADING_DONE_DEG, show_default=True,
              help="Done when the robot stops within this of the target heading, deg (ARIA's default).")
def rotate(url: str, time_scale: float, record: str | None, subclasses: tuple[str, ...],
           delta_deg: float, rot_speed_deg_s: float, tolerance_deg: float) -> None:
    """Turn in place, stop, print the final pose and what was left to turn as JSON
    (x_mm, y_mm, th_deg, residual_deg)."""
    if rot_speed_deg_s <= 0:
        raise click.BadParameter(f"must be > 0, got {rot_speed_deg_s}", param_hint="--rot-speed-deg-s")
    if tolerance_deg <= 0:
        raise click.BadParameter(f"must be > 0, got {tolerance_deg}", param_hint="--tolerance-deg")
    with robot_on(url, time_scale, record, subclasses) as robot:
        pose = robot.rotate(delta_deg, rot_speed_deg_s, tolerance_deg)
        residual_deg = robot.last_residual_deg
    click.echo(json.dumps({**pose_json(pose), "residual_deg": residual_deg}))


@pioneer.command("monitor")
@link_options
@click.option("--count", type=int, default=0, help="Stop after this many SIPs (0: until Ctrl-C).")
@click.option("--json", "as_json", is_flag=True, help="One JSON line per SIP instead of a live table.")
def monitor(url: str, time_scale: float, record: str | None, subclasses: tuple[str, ...],
            count: int, as_json: bool) -> None:
    """Show the live SIP fields until Ctrl-C (motors stay disabled)."""
    with robot_on(url, time_scale, record, subclasses, enable=False) as robot:
        try:
            if as_json:
                _monitor_json(robot, count)
            else:
                _monitor_table(robot, count)
        except KeyboardInterrupt:
            pass


def _sips(robot: Pioneer, count: int) -> Iterator[Sip]:
    n = 0
    while count <= 0 or n < count:
        sip = robot.wait_for(Sip, timeout_s=robot.link_timeout_s)
        assert isinstance(sip, Sip)
        n += 1
        yield sip


def _monitor_json(robot: Pioneer, count: int) -> None:
    for sip in _sips(robot, count):
        click.echo(json.dumps(sip_fields(sip, robot)))
        sys.stdout.flush()


def _monitor_table(robot: Pioneer, count: int) -> None:
    from rich.console import Console
    from rich.live import Live
    from rich.table import Table

    def table(fields: dict[str, Any]) -> Table:
        t = Table(title=f"{robot.identity.name if robot.identity else '?'} on {robot.transport.url}")
        t.add_column("field")
        t.add_column("value", justify="right")
        for key, value in fields.items():
            t.add_row(key, str(value))
        return t

    with Live(console=Console(), refresh_per_second=10) as live:
        for sip in _sips(robot, count):
            live.update(table(sip_fields(sip, robot)))
