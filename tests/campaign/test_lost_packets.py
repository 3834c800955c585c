"""A run where every packet is lost: through the real drivers and the simulated sensor, lost is
NaN in every record downstream of the reader, the journal keeps the `rssi_dbm` key (null), and
the exported table has the column (all NaN), passes validation and reaches the analysis, which
says clearly why nothing can be fitted."""

from __future__ import annotations

import json
import re
import shutil
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from click.testing import CliRunner

from daq.analysis.pipeline import analyze_table
from daq.campaign.launch import run_campaign
from daq.cli import main
from daq.store.export import export_run, journal_table
from daq.store.journal import read_journal
from daq.store.load import read_measurement_table
from daq.store.table import read_table_file, validate_measurement_table

# the transmitter is 150 dB below the receiver's sensitivity: nothing is heard
SILENT = """\
campaign: all-lost
floor_plan:
  bounds_m: [0, 0, 6, 4]
transmitter: {id: ap, position_m: [1, 1], antenna: {height_m: 1.5}}
robots:
  rx1: {role: rx, base: {url: "socket://127.0.0.1:1"}, rssi: {source: serial, url: /dev/null-rssi},
        start_pose: {x_m: 2.0, y_m: 2.0}}
measurement: {mode: stop, spacing_wavelengths: 4, packets_per_stop: 4, dwell_s: 0.2, sample_rate_hz: 20}
sim: {seed: 3, channel: {beta_dbm: -250, eta: 2.0, shadowing: {sigma_db: 0.0}, fading: {nakagami_m: null}}}
plan:
  kind: survey
  speed_m_s: 0.5
  routes:
    - {name: a, points_m: [[2.0, 2.0], [3.0, 2.0]]}
"""


@pytest.fixture(scope="module")
def silent_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    tmp = tmp_path_factory.mktemp("silent")
    campaign = tmp / "silent.yaml"
    campaign.write_text(SILENT)
    result = run_campaign(campaign, tmp / "runs", sim=True, progress=False, handle_signals=False)
    assert result.exit_status == "success", result.reason
    return Path(result.run_dir)


def test_the_journal_keeps_rssi_dbm_for_every_lost_packet(silent_run: Path) -> None:
    journal = read_journal(silent_run)
    events = list(journal.events("rssi"))
    assert events, "a stationary step records its packets, heard or not"
    assert all("rssi_dbm" in e["data"] and e["data"]["rssi_dbm"] is None for e in events)


@pytest.mark.parametrize("suffix", [".parquet", ".csv"])
def test_an_all_lost_export_has_the_column_and_passes_validation(silent_run: Path,
                                                                 tmp_path: Path,
                                                                 suffix: str) -> None:
    out = tmp_path / f"table{suffix}"
    rows = export_run(silent_run, out)
    assert rows > 0
    table = read_table_file(out)  # validates
    assert "rssi_dbm" in table.columns and table["rssi_dbm"].dtype == np.float64
    assert table["rssi_dbm"].isna().all() and len(table) == rows
    in_memory = validate_measurement_table(journal_table(silent_run))
    assert in_memory["rssi_dbm"].isna().all() and len(in_memory) == rows
    pd.testing.assert_series_equal(read_measurement_table(silent_run)["t_s"], in_memory["t_s"])


def test_the_analysis_loads_it_and_says_why_it_cannot_fit(silent_run: Path, tmp_path: Path) -> None:
    out = tmp_path / "table.parquet"
    rows = export_run(silent_run, out)
    result = analyze_table(read_table_file(out))
    # every row is a lost packet of its own (distinct times: none dropped as a duplicate)
    assert result.data["n_rows"] == result.data["n_lost"] == rows
    assert result.data["n_duplicates_dropped"] == 0
    assert result.pooled.path_loss is None
    assert re.search(r"only 0 usable samples \(finite power", result.pooled.errors["path_loss"])
    cli = CliRunner().invoke(main, ["analyze", str(out), "--json", str(tmp_path / "fits.json")])
    assert cli.exit_code == 1
    assert "could not fit path_loss" in cli.output and "could not be made" in cli.output


def test_a_journal_without_the_key_of_lost_packets_still_exports_the_column(
        silent_run: Path, tmp_path: Path) -> None:
    # journals written before lost packets kept their key: the events have no rssi_dbm at all
    old = tmp_path / silent_run.name
    shutil.copytree(silent_run, old)
    journal = old / "journal.jsonl"
    lines = []
    for line in journal.read_text().splitlines():
        doc = json.loads(line)
        if doc["type"] == "event" and "rssi_dbm" in doc["data"]:
            assert doc["data"].pop("rssi_dbm") is None
        lines.append(json.dumps(doc))
    journal.write_text("\n".join(lines) + "\n")
    out = tmp_path / "old.csv"
    rows = export_run(old, out)
    table = read_table_file(out)
    assert rows == len(table) > 0 and table["rssi_dbm"].isna().all()
    assert validate_measurement_table(journal_table(old))["rssi_dbm"].isna().all()
