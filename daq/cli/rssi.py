"""`daq rssi read`: print RSSI samples from any source, one per line."""

from __future__ import annotations

import csv
import io
import json

import click

from daq.cli.options import fail
from daq.devices.rssi import (
    CSV_COLUMNS,
    RssiReader,
    RssiReading,
    RssiSourceError,
    open_reader,
    parse_spec,
)


@click.group()
def rssi() -> None:
    """Read received signal strength from Linux sources, sensors or the simulator."""


def _csv_row(s: RssiReading) -> str:
    d = s.to_dict()
    d["chain_rssi_dbm"] = ";".join(str(v) for v in s.chain_rssi_dbm)
    d["flags"] = ";".join(s.flags)
    buf = io.StringIO()
    csv.writer(buf, lineterminator="").writerow(["" if d[c] is None else d[c] for c in CSV_COLUMNS])
    return buf.getvalue()


@rssi.command("read")
@click.option("--source", "spec", required=True,
              help="iw:IFACE, nl80211:IFACE, procfs:IFACE, radiotap:IFACE, pcap:FILE, "
                   "serial:DEVICE[?baud=&fmt=], sim:CONFIG.yaml")
@click.option("--count", type=click.IntRange(min=1), default=None, help="Stop after N samples.")
@click.option("--format", "fmt", type=click.Choice(["json", "csv"]), default="json", show_default=True)
def read(spec: str, count: int | None, fmt: str) -> None:
    """Print samples, one per line (null rssi_dbm for a frame without a signal field)."""
    sensor = None
    try:
        kind, target, _ = parse_spec(spec)
        if kind == "sim":
            from daq.clock import RealClock
            from daq.devices.rssi_serial import SerialReader
            from daq.floorplan import FloorPlanError
            from daq.sim.channel import ChannelConfigError
            from daq.sim.rssi_sensor import serve_from_config

            try:
                sensor, slave = serve_from_config(target, start=False)
            except (ChannelConfigError, FloorPlanError) as exc:
                raise RssiSourceError(f"{spec}: {exc}") from None
            reader: RssiReader = SerialReader(spec, slave, fmt="line", clock=RealClock(),
                                              source="sim")
        else:
            reader = open_reader(spec)
        reader.open()
        if sensor is not None:
            sensor.start()
        if fmt == "csv":
            click.echo(",".join(CSV_COLUMNS))
        n = 0
        try:
            for s in reader.samples():
                click.echo(json.dumps(s.to_dict()) if fmt == "json" else _csv_row(s))
                n += 1
                if count is not None and n >= count:
                    break
        finally:
            reader.close()
    except RssiSourceError as exc:
        raise fail(exc) from exc
    except KeyboardInterrupt:
        pass
    finally:
        if sensor is not None:
            sensor.stop()
            sensor.transport.close()
