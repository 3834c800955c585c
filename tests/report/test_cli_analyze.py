"""`daq analyze` on CSV, Parquet and a run directory, and its errors."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd
from click.testing import CliRunner

from daq.cli import main
from daq.store.documents import (
    DataKey,
    descriptor_document,
    event_document,
    start_document,
    step_done_document,
    stop_document,
)
from daq.store.journal import JournalWriter

FAST = ["--n-boot", "50", "--pool-antennas"]


def _run(args: list[str]) -> object:
    return CliRunner().invoke(main, ["analyze", *args], catch_exceptions=False)


def test_csv_to_json_and_report(tmp_path: Path, survey_table: pd.DataFrame) -> None:
    csv = tmp_path / "t.csv"
    survey_table.iloc[::2].to_csv(csv, index=False)
    result = _run([str(csv), "--json", str(tmp_path / "a.json"), "--report",
                   str(tmp_path / "a.html"), "--by", "antenna", *FAST])
    assert result.exit_code == 0, result.output
    assert "[pooled] β =" in result.output and "[antenna=omni-dir]" in result.output
    doc = json.loads((tmp_path / "a.json").read_text())
    assert doc["path_loss"]["eta"] > 2.0
    assert doc["provenance"]["sha256"]
    assert [g["group"]["antenna"] for g in doc["groups"]] == ["omni-dir", "omni-omni"]
    assert (tmp_path / "a.html").stat().st_size > 100_000


def test_parquet_and_json_on_stdout(tmp_path: Path, survey_table: pd.DataFrame) -> None:
    pq = tmp_path / "t.parquet"
    survey_table.to_parquet(pq, index=False)
    result = _run([str(pq), "--json", "-", "--window-lambda", "10", *FAST])
    assert result.exit_code == 0, result.output
    doc = json.loads(result.output)
    assert [s["window_lambda"] for s in doc["shadowing"]] == [10.0]


def _write_run(root: Path, table: pd.DataFrame) -> Path:
    uid = "20260101T000000-survey-abc123"
    keys = {k: DataKey("number", u) for k, u in (("rssi_dbm", "dBm"), ("rx_x_m", "m"),
                                                 ("rx_y_m", "m"), ("tx_x_m", "m"),
                                                 ("tx_y_m", "m"))}
    keys["route"] = DataKey("string", "")
    run_dir = root / uid
    t0 = 1000.0
    with JournalWriter(run_dir / "journal.jsonl") as journal:
        journal.write(start_document(uid=uid, time_s=t0, campaign="survey", version="0.1.0",
                                     calibration={"rx1": {"odometry": {}}}))
        desc = descriptor_document(run_start=uid, name="rssi", data_keys=keys, time_s=t0)
        journal.write(desc)
        for seq, row in enumerate(table.itertuples(), start=1):
            rssi = None if np.isnan(row.rssi_dbm) else float(row.rssi_dbm)
            journal.write(event_document(
                descriptor=desc, seq_num=seq, time_s=t0 + row.t_s, step_id=row.route,
                data={"rssi_dbm": rssi, "rx_x_m": row.rx_x_m, "rx_y_m": row.rx_y_m,
                      "tx_x_m": row.tx_x_m, "tx_y_m": row.tx_y_m, "route": row.route}))
        for route in table["route"].unique():
            journal.write(step_done_document(run_start=uid, step_id=route, time_s=t0 + 100,
                                             n_events=int((table["route"] == route).sum())))
        journal.write(stop_document(run_start=uid, time_s=t0 + 200, exit_status="success"))
    return run_dir


def test_run_directory(tmp_path: Path, survey_table: pd.DataFrame) -> None:
    run_dir = _write_run(tmp_path / "runs", survey_table.iloc[::3])
    result = _run([str(run_dir), "--json", str(tmp_path / "r.json"), *FAST])
    assert result.exit_code == 0, result.output
    doc = json.loads((tmp_path / "r.json").read_text())
    run = doc["provenance"]["runs"][0]
    assert run["uid"] == run_dir.name and run["campaign"] == "survey"
    assert run["exit_status"] == "success" and run["calibration"] == ["rx1"]
    assert len(run["journal_sha256"]) == 64
    assert doc["data"]["n_rows"] == len(survey_table.iloc[::3])


def test_bad_inputs_give_clear_errors(tmp_path: Path) -> None:
    bad = tmp_path / "bad.csv"
    bad.write_text("t_s,rx_x_m\n0,1\n")
    result = _run([str(bad)])
    assert result.exit_code != 0 and "missing required column" in result.output
    odd = tmp_path / "t.txt"
    odd.write_text("x")
    result = _run([str(odd)])
    assert result.exit_code != 0 and "unknown table format" in result.output


def test_bad_options_and_columns_are_named(tmp_path: Path, survey_table: pd.DataFrame) -> None:
    csv = tmp_path / "t.csv"
    survey_table.iloc[:200].to_csv(csv, index=False)
    result = _run([str(csv), "--window-lambda", "-1"])
    assert result.exit_code != 0 and "--window-lambda" in result.output
    result = _run([str(csv), "--by", "floor"])
    assert result.exit_code != 0 and "no such column" in result.output
