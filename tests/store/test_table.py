"""The measurement table contract: validation, dtypes, CSV/Parquet round trips, clear errors."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from daq.store.load import read_measurement_table
from daq.store.table import (
    OPTIONAL_COLUMNS,
    REQUIRED_COLUMNS,
    TableError,
    validate_measurement_table,
    write_measurement_table,
)


def _table(n: int = 5) -> pd.DataFrame:
    rng = np.random.default_rng(1)
    return pd.DataFrame(
        {
            "rssi_dbm": rng.uniform(-90, -30, n),
            "t_s": np.arange(n, dtype=float) * 0.1,
            "rx_x_m": rng.uniform(0, 10, n),
            "rx_y_m": rng.uniform(0, 10, n),
            "tx_x_m": np.full(n, 1.0),
            "tx_y_m": np.full(n, 2.0),
            "route": ["r1"] * n,
            "seq": np.arange(n),
            "my_extra": ["a"] * n,
        }
    )


def test_required_first_then_optional_then_extra() -> None:
    out = validate_measurement_table(_table())
    assert tuple(out.columns[:6]) == REQUIRED_COLUMNS
    assert list(out.columns[6:]) == ["route", "seq", "my_extra"]
    assert out["seq"].dtype == "Int64"
    assert out["t_s"].dtype == np.float64
    assert set(OPTIONAL_COLUMNS) >= {"route", "step_id", "noise_dbm", "tx_z_m"}


def test_input_not_modified() -> None:
    df = _table()
    before = df.copy()
    validate_measurement_table(df)
    pd.testing.assert_frame_equal(df, before)


def test_missing_column_named() -> None:
    df = _table().drop(columns=["tx_y_m"])
    with pytest.raises(TableError, match=r"my\.csv: missing required column\(s\) \['tx_y_m'\]"):
        validate_measurement_table(df, source="my.csv")


def test_non_numeric_names_row_and_column() -> None:
    df = _table()
    df["rx_x_m"] = df["rx_x_m"].astype(object)
    df.loc[3, "rx_x_m"] = "three"
    with pytest.raises(TableError, match=r"'rx_x_m' must be numeric; row 3 .*'three'"):
        validate_measurement_table(df)


def test_nan_position_rejected_nan_rssi_kept() -> None:
    df = _table()
    df.loc[2, "rssi_dbm"] = np.nan
    out = validate_measurement_table(df)
    assert np.isnan(out["rssi_dbm"][2])
    df.loc[1, "rx_y_m"] = np.nan
    with pytest.raises(TableError, match=r"'rx_y_m' must be finite in every row; row 1"):
        validate_measurement_table(df)


def test_rssi_in_wrong_units_rejected() -> None:
    df = _table()
    df.loc[4, "rssi_dbm"] = -4000.0  # centi-dBm by mistake
    with pytest.raises(TableError, match=r"rssi_dbm' row 4 .*plausible range"):
        validate_measurement_table(df)


def test_non_integer_seq_rejected() -> None:
    df = _table()
    df["seq"] = df["seq"].astype(float)
    df.loc[1, "seq"] = 1.5
    with pytest.raises(TableError, match=r"'seq' must hold integers; row 1"):
        validate_measurement_table(df)


@pytest.mark.parametrize("name", ["t.csv", "t.parquet", "t.pq"])
def test_round_trip(tmp_path: Path, name: str) -> None:
    df = _table()
    df.loc[2, "rssi_dbm"] = np.nan
    df.loc[3, "route"] = None
    path = tmp_path / "sub" / name
    write_measurement_table(df, path)
    back = read_measurement_table(path)
    expected = validate_measurement_table(df)
    pd.testing.assert_frame_equal(back, expected, check_dtype=False)
    assert back["seq"].dtype == "Int64"
    assert pd.isna(back["route"][3])
    assert not list(path.parent.glob(".*.tmp"))


def test_csv_with_bad_cell_names_file(tmp_path: Path) -> None:
    path = tmp_path / "bad.csv"
    path.write_text("t_s,rx_x_m,rx_y_m,tx_x_m,tx_y_m,rssi_dbm\n0,1,2,3,4,-50\n0.1,1,2,3,x,-51\n")
    with pytest.raises(TableError, match=r"bad\.csv: column 'tx_y_m' must be numeric; row 1"):
        read_measurement_table(path)


def test_csv_blank_rssi_is_nan(tmp_path: Path) -> None:
    path = tmp_path / "ok.csv"
    path.write_text("t_s,rx_x_m,rx_y_m,tx_x_m,tx_y_m,rssi_dbm\n0,1,2,3,4,\n0.1,1,2,3,4,-51\n")
    out = read_measurement_table(path)
    assert np.isnan(out["rssi_dbm"][0]) and out["rssi_dbm"][1] == -51


def test_unknown_format_and_missing_file(tmp_path: Path) -> None:
    with pytest.raises(TableError, match=r"unknown table format '\.xlsx'"):
        write_measurement_table(_table(), tmp_path / "t.xlsx")
    (tmp_path / "t.txt").write_text("x")
    with pytest.raises(TableError, match=r"unknown table format '\.txt'"):
        read_measurement_table(tmp_path / "t.txt")
    with pytest.raises(FileNotFoundError, match="no such measurement table"):
        read_measurement_table(tmp_path / "nope.csv")


def test_not_a_dataframe() -> None:
    with pytest.raises(TableError, match="expected a pandas DataFrame"):
        validate_measurement_table({"t_s": [0]})  # type: ignore[arg-type]


def test_schema_makes_the_validator_lists() -> None:
    from daq.store import schema
    from daq.store.table import COLUMN_UNITS, OPTIONAL_COLUMNS, REQUIRED_COLUMNS

    assert REQUIRED_COLUMNS == tuple(c.name for c in schema.COLUMNS if c.required)
    assert set(OPTIONAL_COLUMNS) == {c.name for c in schema.COLUMNS if not c.required}
    assert all(COLUMN_UNITS[c.name] == c.unit for c in schema.COLUMNS)
    # units in the names: every column with a unit says it in its suffix
    suffix = {"s": "_s", "m": "_m", "dBm": "_dbm", "deg": "_deg", "MHz": "_mhz"}
    assert all(c.name.endswith(suffix[c.unit]) for c in schema.COLUMNS if c.unit)


def test_a_run_where_every_packet_was_lost_exports_a_valid_table(tmp_path: Path) -> None:
    """Lost is NaN and the rssi_dbm column is there even when no packet arrived."""
    from daq.campaign.runner import RSSI_KEYS
    from daq.store.documents import (
        descriptor_document,
        event_document,
        start_document,
        step_done_document,
        stop_document,
    )
    from daq.store.export import export_run
    from daq.store.journal import JournalWriter
    from daq.store.load import read_measurement_table

    run = tmp_path / "run"
    with JournalWriter(run / "journal.jsonl") as journal:
        journal.write(start_document(uid="u1", time_s=0.0, campaign="c"))
        desc = descriptor_document(run_start="u1", name="rssi", data_keys=RSSI_KEYS, time_s=0.0)
        journal.write(desc)
        for i in range(4):
            journal.write(event_document(
                descriptor=desc, seq_num=i + 1, time_s=1.0 + i, step_id="s",
                data={"rssi_dbm": float("nan"), "rx_x_m": 1.0, "rx_y_m": 2.0, "tx_x_m": 3.0,
                      "tx_y_m": 4.0, "route": "r"}))
        journal.write(step_done_document(run_start="u1", step_id="s", time_s=5.0, n_events=4))
        journal.write(stop_document(run_start="u1", time_s=6.0, exit_status="success"))
    for name in ("t.csv", "t.parquet"):
        export_run(run, tmp_path / name, fmt=name.split(".")[1])
        table = read_measurement_table(tmp_path / name)
        assert len(table) == 4 and table["rssi_dbm"].isna().all()
