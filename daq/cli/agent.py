"""`daq agent ...`: serve a robot over signed MAVLink 2, and make signing keys."""

from __future__ import annotations

import io
import logging
import sys
from pathlib import Path
from typing import cast

import click


@click.group()
def agent() -> None:
    """Robot-side agent: one robot's devices over signed MAVLink 2."""


@agent.command("keygen")
@click.option("--out", "out", required=True, type=click.Path(dir_okay=False, path_type=Path),
              help="Key file to create (mode 0600).")
@click.option("--force", is_flag=True, help="Replace an existing key file.")
def keygen(out: Path, force: bool) -> None:
    """Create a random 32-byte MAVLink 2 signing key (64 hex characters)."""
    from daq.agent.keys import KeyFileError, generate_key_file

    try:
        path = generate_key_file(out, overwrite=force)
    except (KeyFileError, OSError) as exc:
        raise click.ClickException(str(exc)) from None
    click.echo(str(path))


@agent.command("serve")
@click.option("--config", "config_file", required=True, type=click.Path(dir_okay=False, path_type=Path),
              help="Agent configuration (YAML): system id, listen address, key file, robot devices.")
@click.option("--bind", default=None, help="Address to listen on instead of the configured host "
              "(default 127.0.0.1 unless the configuration says otherwise).")
@click.option("--time-scale", type=float, default=1.0, show_default=True,
              help="Clock scale, for robots that are simulated faster than real time.")
@click.option("-v", "--verbose", is_flag=True, help="Log every rejected message and command.")
@click.option("--exit-on-stdin-eof", is_flag=True,
              help="Stop (and stop the robot) when standard input closes: for an agent started by "
              "a supervisor through a pipe, so that it ends with its supervisor, even after kill -9.")
def serve(config_file: Path, bind: str | None, time_scale: float, verbose: bool,
          exit_on_stdin_eof: bool) -> None:
    """Serve the configured robot until SIGINT/SIGTERM; the robot stops however this ends.

    Prints `listening on SCHEME:HOST:PORT` as its first line of standard output.
    """
    from daq.agent.config import load_agent_config
    from daq.agent.dialect import load_dialect
    from daq.agent.keys import KeyFileError, load_key_file
    from daq.agent.link import LinkError, MavLink
    from daq.agent.server import Agent, run_agent
    from daq.campaign.launch import sped_up_device_options
    from daq.campaign.robot import RobotError
    from daq.campaign.robots import LocalRobot
    from daq.campaign.spec import SpecError
    from daq.clock import RealClock
    from daq.devices.servo import CalibrationError

    if verbose:
        logging.getLogger().setLevel(min(logging.INFO, logging.getLogger().level or logging.INFO))
    try:
        config = load_agent_config(config_file, bind=bind)
        key = load_key_file(config.key_file)
    except (SpecError, KeyFileError) as exc:
        raise click.ClickException(str(exc)) from None
    clock = RealClock(time_scale)
    options = sped_up_device_options(clock) if time_scale > 1.0 else {}
    robot = LocalRobot(config.robot, clock=clock, **options)
    try:
        robot.connect()
    except (RobotError, CalibrationError) as exc:
        raise click.ClickException(str(exc)) from None
    try:
        link = MavLink(load_dialect(), config.listen, server=True)
    except LinkError as exc:
        robot.close()
        raise click.ClickException(str(exc)) from None
    # signed-stream timestamps survive a restart, so frames recorded earlier stay rejected
    state = config.key_file.with_name(config.key_file.name + f".streams-{config.system_id}.json")
    try:
        served = Agent(robot, link, key, system_id=config.system_id, clock=clock, replay_state=state)
    except ValueError as exc:
        robot.close()
        link.close()
        raise click.ClickException(str(exc)) from None
    click.echo(f"listening on {config.listen.scheme}:{config.listen.host}:{link.bound_port}")
    sys.stdout.flush()
    if exit_on_stdin_eof:
        import threading

        def watch_supervisor() -> None:
            while cast(io.BufferedReader, sys.stdin.buffer).read1(4096):
                pass
            logging.getLogger("daq.agent").warning("supervisor gone (standard input closed): stopping")
            served.shutdown()

        threading.Thread(target=watch_supervisor, name="agent-supervisor-watch", daemon=True).start()
    run_agent(served)
