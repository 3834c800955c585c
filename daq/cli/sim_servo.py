"""`daq sim servo`: serve the antenna servo node on a pty, as firmware under simavr or a model."""

from __future__ import annotations

import signal
import sys
import threading
from pathlib import Path

import click

from daq.cli.options import parse_hostport


@click.command("servo")
@click.option("--firmware", "firmware", type=click.Path(dir_okay=False, path_type=Path),
              help="Run this servo.elf under simavr (needs `make -C firmware`).")
@click.option("--model", is_flag=True, help="Serve the Python model of the firmware instead.")
@click.option("--pty", "use_pty", is_flag=True, default=True,
              help="Serve on a pseudo-terminal (the default); its path is the first stdout line.")
@click.option("--tcp", "tcp", metavar="HOST:PORT",
              help="Serve the model on this TCP address instead (port 0: any free port).")
@click.option("--tcp-port", type=int, default=None, hidden=True,
              help="Old form of --tcp 127.0.0.1:PORT.")
def sim_servo(firmware: Path | None, model: bool, use_pty: bool, tcp: str | None,
              tcp_port: int | None) -> None:
    """Serve a simulated antenna servo node speaking the MAVLink 2 subset at 57 600 baud.

    The first line on stdout is the pty path, or socket://HOST:PORT with --tcp.
    """
    if (firmware is None) == (not model):
        raise click.UsageError("give exactly one of --firmware ELF or --model")
    if tcp is not None and tcp_port is not None:
        raise click.UsageError("give --tcp HOST:PORT (--tcp-port is its old form), not both")
    address = parse_hostport(tcp) if tcp is not None else (
        ("127.0.0.1", tcp_port) if tcp_port is not None else None)
    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    if firmware is not None:
        if address is not None:
            raise click.UsageError("--tcp is for --model; the firmware is served on a pty")
        from daq.sim.simavr import SimavrBridge, SimavrError

        try:
            bridge = SimavrBridge(firmware)
            path = bridge.start()
        except SimavrError as exc:
            raise click.ClickException(str(exc)) from exc
        click.echo(path)
        sys.stdout.flush()
        try:
            while not stop.wait(0.5):
                if not bridge.alive:
                    raise click.ClickException("the simavr harness exited; see its stderr")
        finally:
            bridge.close()
        return
    from daq.sim.servo import serve_servo_model

    server, url = serve_servo_model(tcp_host=address[0] if address else "127.0.0.1",
                                    tcp_port=address[1] if address else None)
    click.echo(url)
    sys.stdout.flush()
    try:
        while not stop.wait(0.2):
            if not server.running:
                raise click.ClickException(f"servo model stopped: {server.error}")
    finally:
        server.stop()
