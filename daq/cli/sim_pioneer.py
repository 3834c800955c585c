"""`daq sim pioneer`: serve a simulated Pioneer 3-AT on TCP or a pty until killed."""

from __future__ import annotations

import signal
import sys
import threading
from types import FrameType

import click

from daq.cli.options import parse_hostport
from daq.clock import RealClock
from daq.sim.pioneer import PioneerErrors, PioneerErrorsError, PioneerModel, PioneerSimServer
from daq.sim.server import ServerError


@click.command("pioneer")
@click.option("--tcp", "tcp", metavar="HOST:PORT", help="Listen on this TCP address (port 0: any).")
@click.option("--pty", "use_pty", is_flag=True, help="Serve on a new pseudo-terminal.")
@click.option("--time-scale", type=float, default=1.0, show_default=True,
              help="Simulated seconds per real second.")
@click.option("--seed", type=int, default=0, show_default=True, help="Random seed of the noise.")
@click.option("--errors", "errors_file", type=click.Path(dir_okay=False),
              help="YAML mapping of injected errors (see README, 'Simulated Pioneer').")
@click.option("--subclass", type=click.Choice(["p3at", "p3at-sh"]), default="p3at",
              show_default=True, help="Subclass announced in SYNC2/CONFIGpac.")
@click.option("--name", default="daqsim", show_default=True, help="Robot name in SYNC2.")
@click.option("--no-gyro", is_flag=True, help="Simulate a robot without a gyro (GyroType 0).")
@click.option("--signed-positions", is_flag=True,
              help="Send XPOS/YPOS as signed 16-bit words, as AMRISim does (default: 15-bit).")
@click.option("--ignore-command", "ignore_commands", type=click.IntRange(0, 255), multiple=True,
              help="Drop this command number unanswered (repeatable), e.g. 18 for no CONFIGpac.")
def sim_pioneer(tcp: str | None, use_pty: bool, time_scale: float, seed: int,
                errors_file: str | None, subclass: str, name: str, no_gyro: bool,
                signed_positions: bool, ignore_commands: tuple[int, ...]) -> None:
    """Serve one simulated Pioneer 3-AT speaking P2OS until killed (SIGINT/SIGTERM).

    The first stdout line is the address to connect to: the pty device path with --pty,
    socket://HOST:PORT with --tcp.
    """
    if bool(tcp) == use_pty:
        raise click.UsageError("give exactly one of --tcp HOST:PORT or --pty")
    if time_scale <= 0:
        raise click.BadParameter(f"must be > 0, got {time_scale}", param_hint="--time-scale")
    try:
        errors = PioneerErrors.from_yaml(errors_file) if errors_file else PioneerErrors()
    except PioneerErrorsError as exc:
        raise click.BadParameter(str(exc), param_hint="--errors") from exc
    model = PioneerModel(subclass=subclass, name=name, errors=errors, seed=seed, gyro=not no_gyro,
                         signed_positions=signed_positions)
    server = PioneerSimServer(model, clock=RealClock(time_scale))
    server.set_faults(ignore_commands=frozenset(ignore_commands))
    stop = threading.Event()

    def on_signal(signum: int, frame: FrameType | None) -> None:
        stop.set()

    old = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        try:
            if tcp:
                host, port = parse_hostport(tcp)
                bound = server.serve_tcp(host, port)
                click.echo(f"socket://{bound[0]}:{bound[1]}")
            else:
                click.echo(server.serve_pty())
        except ServerError as exc:
            raise click.ClickException(str(exc)) from exc
        sys.stdout.flush()
        while not stop.is_set() and not server.wait(0.2):
            pass
    finally:
        server.stop()
        for s, handler in old.items():
            signal.signal(s, handler)
    if server.error is not None:
        raise click.ClickException(f"simulator stopped on an error: {server.error!r}")
    if model.exit_code is not None:
        sys.exit(model.exit_code)
