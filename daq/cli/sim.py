"""`daq sim ...`: serve simulated devices that speak the real wire protocols."""

from __future__ import annotations

from daq.cli import LazyGroup

import click

SIM_COMMANDS: dict[str, str] = {
    "pioneer": "daq.cli.sim_pioneer:sim_pioneer",
    "servo": "daq.cli.sim_servo:sim_servo",
    "channel": "daq.cli.sim_channel:sim_channel",
}


@click.group(cls=LazyGroup, lazy=SIM_COMMANDS)
def sim() -> None:
    """Serve simulated devices (Pioneer base, antenna servo, radio channel)."""
