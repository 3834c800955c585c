"""`daq sim channel`: simulate RSSI along routes in a floor plan and write a measurement table."""

from __future__ import annotations

import json
from pathlib import Path

import click
import pandas as pd

from daq.cli.options import CommandError, fail


@click.command("channel")
@click.option("--plan", "plan_path", required=True, type=click.Path(dir_okay=False),
              help="Floor plan YAML (standalone, or a campaign file with floor_plan: and channel:).")
@click.option("--route", "route_path", required=True, type=click.Path(dir_okay=False),
              help="CSV of poses: rx_x_m, rx_y_m, tx_x_m, tx_y_m [t_s, route, tx_id, rx_z_m, tx_z_m, "
                   "rx_pointing_deg, tx_pointing_deg].")
@click.option("--out", "out_path", required=True, type=click.Path(dir_okay=False),
              help="Measurement table to write (.csv or .parquet).")
@click.option("--config", "config_path", type=click.Path(dir_okay=False), default=None,
              help="Channel config YAML (channel:, seed:); default: the plan file's channel: section.")
@click.option("--seed", type=int, default=None, help="Override the seed.")
def sim_channel(plan_path: str, route_path: str, out_path: str, config_path: str | None, seed: int | None) -> None:
    """Write one simulated RSSI sample per route row; print a JSON summary."""
    from daq.floorplan import FloorPlan, FloorPlanError
    from daq.sim.channel import ChannelConfigError, ChannelParams, ChannelWorld
    from daq.store.table import TableError, validate_measurement_table, write_measurement_table

    try:
        from daq.yamlsafe import YamlError, read_yaml_file

        try:
            data = read_yaml_file(plan_path, what="floor plan") or {}
        except YamlError as exc:
            raise FloorPlanError(str(exc)) from None
        if not isinstance(data, dict):
            raise FloorPlanError(f"{plan_path}: floor plan must be a mapping")
        plan_data = data.get("floor_plan") or {k: v for k, v in data.items() if k not in ("channel", "seed")}
        plan = FloorPlan.from_mapping(plan_data, source=plan_path, base_dir=Path(plan_path).parent)
        if config_path is not None:
            world = ChannelWorld.from_yaml(config_path, plan=plan)
        else:
            world = ChannelWorld(ChannelParams.from_mapping(data.get("channel"), source=plan_path), plan,
                                 int(data.get("seed", 0)))
        if seed is not None:
            world.seed = seed
        try:
            route = pd.read_csv(route_path)
        except (OSError, pd.errors.ParserError, pd.errors.EmptyDataError) as exc:
            raise ChannelConfigError(f"{route_path}: cannot read route CSV: {exc}") from None
        try:
            table = world.simulate_table(route)
        except ChannelConfigError as exc:
            raise ChannelConfigError(f"{route_path}: {exc}") from None
        table = validate_measurement_table(table, source=out_path)
        write_measurement_table(table, out_path)
    except (FloorPlanError, ChannelConfigError, TableError) as exc:
        raise fail(exc) from exc
    except OSError as exc:
        raise CommandError(f"{out_path}: {exc.strerror or exc}") from exc
    lost = int(table["rssi_dbm"].isna().sum())
    click.echo(json.dumps({"out": out_path, "rows": len(table), "lost": lost,
                           "below_sensitivity": int(table["below_sensitivity"].sum()), "seed": world.seed}))
