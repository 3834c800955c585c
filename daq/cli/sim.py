"""`daq sim ...`: serve simulated devices that speak the real wire protocols."""

from __future__ import annotations

import click

from daq.cli import LazyGroup

SIM_COMMANDS: dict[str, tuple[str, str]] = {
    "pioneer": ("daq.cli.sim_pioneer:sim_pioneer",
                "Serve one simulated Pioneer 3-AT speaking P2OS until killed (SIGINT/SIGTERM)."),
    "servo": ("daq.cli.sim_servo:sim_servo",
              "Serve a simulated antenna servo node speaking the MAVLink 2 subset at 57 600 baud."),
    "channel": ("daq.cli.sim_channel:sim_channel",
                "Write one simulated RSSI sample per route row; print a JSON summary."),
}


@click.group(cls=LazyGroup, lazy=SIM_COMMANDS, prefix="sim")
def sim() -> None:
    """Serve simulated devices (Pioneer base, antenna servo, radio channel)."""
