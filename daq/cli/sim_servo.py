"""`daq sim servo`: serve the antenna servo node on a pty, as firmware under simavr or a model."""

from __future__ import annotations

import signal
import sys
import threading
from pathlib import Path

import click


@click.command("servo")
@click.option("--firmware", "firmware", type=click.Path(dir_okay=False, path_type=Path),
              help="Run this servo.elf under simavr (needs `make -C firmware`).")
@click.option("--model", is_flag=True, help="Serve the Python model of the firmware instead.")
@click.option("--pty", "use_pty", is_flag=True, default=True,
              help="Serve on a pseudo-terminal (the default); its path is the first stdout line.")
@click.option("--tcp-port", type=int, default=None,
              help="Serve the model on this TCP port instead (0 = any free port).")
def sim_servo(firmware: Path | None, model: bool, use_pty: bool, tcp_port: int | None) -> None:
    """Serve a simulated antenna servo node speaking the MAVLink 2 subset at 57 600 baud."""
    if (firmware is None) == (not model):
        raise click.UsageError("give exactly one of --firmware ELF or --model")
    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    if firmware is not None:
        if tcp_port is not None:
            raise click.UsageError("--tcp-port is for --model; the firmware is served on a pty")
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

    server, address = serve_servo_model(tcp_port=tcp_port)
    click.echo(address)
    sys.stdout.flush()
    try:
        while not stop.wait(0.2):
            if not server.running:
                raise click.ClickException(f"servo model stopped: {server.error}")
    finally:
        server.stop()
