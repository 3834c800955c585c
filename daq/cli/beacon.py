"""`daq beacon send`: the TX robot's UDP beacon (tx id, sequence number, send time)."""

from __future__ import annotations

import json

import click

from daq.cli.options import fail
from daq.devices.beacon import BeaconError, BeaconSender


@click.group()
def beacon() -> None:
    """Send measurement beacons."""


def _address(text: str) -> tuple[str, int]:
    host, sep, port = text.rpartition(":")
    if not sep or not host or not port.isdigit():
        raise click.BadParameter(f"expected ADDR:PORT such as 192.168.1.255:5005, got {text!r}")
    return host.strip("[]"), int(port)


@beacon.command("send")
@click.option("--to", "to", required=True, help="Destination ADDR:PORT (a broadcast address is fine).")
@click.option("--rate-hz", type=click.FloatRange(min=0, min_open=True), default=50.0, show_default=True)
@click.option("--tx-id", type=click.IntRange(0, 255), default=0, show_default=True)
@click.option("--count", type=click.IntRange(min=1), default=None, help="Stop after N packets (default: run).")
@click.option("--length", type=click.IntRange(min=31, max=1400), default=100, show_default=True,
              help="Payload bytes.")
def send(to: str, rate_hz: float, tx_id: int, count: int | None, length: int) -> None:
    """Send beacons; print a JSON summary (sent, first/last seq) on exit."""
    host, port = _address(to)
    try:
        sender = BeaconSender(host, port, tx_id=tx_id, rate_hz=rate_hz, length=length)
        first = sender.seq
        try:
            sender.run(count)
        except KeyboardInterrupt:
            pass
        finally:
            sender.close()
    except BeaconError as exc:
        raise fail(exc) from exc
    click.echo(json.dumps({"to": f"{host}:{port}", "tx_id": tx_id, "sent": sender.sent, "first_seq": first,
                           "last_seq": (sender.seq - 1) & 0xFFFFFFFF}))
