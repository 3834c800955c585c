"""The measurement table's columns in one place: name, dtype, unit, whether a table must have it,
whether it may be missing in a row. The validator (`daq.store.table`), the export's column
order and Parquet metadata, and the columns analysis and mapping require are all made from it.

One row per RSSI sample. `rssi_dbm` is NaN for a lost packet (no value), and the column is
always present, even when every packet was lost.
"""

from __future__ import annotations

from dataclasses import dataclass

__all__ = ["COLUMNS", "Column", "column_units", "finite_columns", "link_end_columns", "optional_dtypes",
           "position_columns", "required_columns"]


@dataclass(frozen=True)
class Column:
    """One column: `dtype` a pandas dtype name ("float64", "Int64", "str"), `unit` its unit
    ("" for a label or a count), `required` in every table, `nullable` NaN/missing allowed in
    a row (a required, not nullable column is finite in every row)."""

    name: str
    dtype: str
    unit: str
    required: bool = False
    nullable: bool = True
    description: str = ""


COLUMNS: tuple[Column, ...] = (
    Column("t_s", "float64", "s", True, False, "sample time on the run's clock"),
    Column("rx_x_m", "float64", "m", True, False, "receiver antenna x, floor-plan frame"),
    Column("rx_y_m", "float64", "m", True, False, "receiver antenna y"),
    Column("tx_x_m", "float64", "m", True, False, "transmitter antenna x"),
    Column("tx_y_m", "float64", "m", True, False, "transmitter antenna y"),
    Column("rssi_dbm", "float64", "dBm", True, True,
           "received power; NaN: packet lost; below −150 dBm: a 'not heard' sentinel"),
    Column("route", "str", "", description="route (or step) the sample belongs to"),
    Column("tx_id", "str", "", description="transmitter name"),
    Column("rx_id", "str", "", description="receiver name"),
    Column("rx_heading_deg", "float64", "deg", description="receiver heading, CCW from +x"),
    Column("antenna", "str", "", description="antenna configuration (tx/rx)"),
    Column("channel_mhz", "float64", "MHz", description="carrier centre frequency"),
    Column("seq", "Int64", "", description="beacon sequence number"),
    Column("tx_z_m", "float64", "m", description="transmitter antenna height"),
    Column("rx_z_m", "float64", "m", description="receiver antenna height"),
    Column("step_id", "str", "", description="campaign step"),
    Column("tx_heading_deg", "float64", "deg", description="transmitter heading"),
    Column("noise_dbm", "float64", "dBm", description="noise floor reported with the sample"),
    Column("campaign", "str", "", description="campaign name (a dataset partition key)"),
    Column("run", "str", "", description="exported run uid (a dataset partition key)"),
)

_BY_NAME = {c.name: c for c in COLUMNS}
# Units of columns that are not table columns but appear beside them (datasets, exports).
_EXTRA_UNITS = {"run_uid": ""}


def required_columns() -> tuple[str, ...]:
    """Columns every measurement table has, in canonical order."""
    return tuple(c.name for c in COLUMNS if c.required)


def finite_columns() -> tuple[str, ...]:
    """Required columns that must be finite in every row (time and positions)."""
    return tuple(c.name for c in COLUMNS if c.required and not c.nullable)


def position_columns() -> tuple[str, ...]:
    """The two ends' planar positions (m): what the analysis and the mapping need beside power."""
    return ("rx_x_m", "rx_y_m", "tx_x_m", "tx_y_m")


def link_end_columns() -> tuple[str, ...]:
    """A link's transmitter then receiver position (m), as the mapping's ray model reads them."""
    return ("tx_x_m", "tx_y_m", "rx_x_m", "rx_y_m")


def optional_dtypes() -> dict[str, str]:
    """Optional columns with their fixed dtypes."""
    return {c.name: c.dtype for c in COLUMNS if not c.required}


def column_units() -> dict[str, str]:
    """Unit of every column the schema knows (as written into Parquet metadata)."""
    return {**{c.name: c.unit for c in COLUMNS}, **_EXTRA_UNITS}


def column(name: str) -> Column | None:
    """The schema's entry for `name`, or None for a column it does not know."""
    return _BY_NAME.get(name)
