"""Datasets: streamed export of runs into a hive-partitioned Parquet dataset (units and
provenance in the schema metadata, re-export replaces), the streamed table equals the in-memory
one, and the export's memory is bounded per sample."""

from __future__ import annotations

import hashlib
import json
import subprocess
import sys
from pathlib import Path

import pandas as pd
import pyarrow.parquet as pq
import pytest
from click.testing import CliRunner

from daq import __version__
from daq.cli import main
from daq.store.dataset import (
    DatasetError,
    export_dataset,
    list_partitions,
    read_dataset,
)
from daq.store.documents import (
    DataKey,
    descriptor_document,
    event_document,
    start_document,
    step_done_document,
    stop_document,
)
from daq.store.export import export_run, iter_table_batches, journal_table
from daq.store.journal import JournalWriter
from daq.store.synthetic import EXPORT_PROBE, write_synthetic_journal
from daq.store.table import table_metadata, validate_measurement_table, write_measurement_table

KEYS = {"rssi_dbm": DataKey("number", "dBm"), "rx_x_m": DataKey("number", "m"),
        "rx_y_m": DataKey("number", "m"), "tx_x_m": DataKey("number", "m"),
        "tx_y_m": DataKey("number", "m"), "route": DataKey("string", ""),
        "rx_servo_deg": DataKey("number", "deg"), "flag": DataKey("boolean", ""),
        "seq": DataKey("integer", ""), "angle_deg": DataKey("number", "deg"),
        "note": DataKey("string", "")}


def tricky_run(root: Path, uid: str, *, resumes: tuple[str, ...] = (), t0: float = 1000.0,
               partial: bool = False, torn: bool = False) -> Path:
    """A run with what the export must get right: a redone attempt, a step without step_done,
    events without a step, keys that come and go, all-null and boolean columns, a virtual clock
    and (optionally) a torn last line."""
    run_dir = root / uid
    with JournalWriter(run_dir / "journal.jsonl") as journal:
        journal.write(start_document(uid=uid, time_s=t0, campaign="tricky", resumes=list(resumes),
                                     clock="virtual", clock_s=5.0))
        desc = descriptor_document(run_start=uid, name="rssi", data_keys=KEYS, time_s=t0)
        journal.write(desc)
        seq = 0
        for s in range(4):
            step = f"r{s}/leg00"
            for attempt in range(2 if s == 1 else 1):
                for k in range(50):
                    seq += 1
                    data = {"rx_x_m": 0.01 * k + s, "rx_y_m": 2.0, "tx_x_m": 0.0, "tx_y_m": 0.0,
                            "route": f"r{s}", "rssi_dbm": None if k % 7 == 0 else -50.0 - k % 5,
                            "rx_servo_deg": None, "seq": seq}
                    if k % 3 == 0:
                        data["flag"] = k % 2 == 0
                    if k % 11 == 0:
                        data.pop("route")
                    if s == 2:
                        data["angle_deg"] = float(k)
                    if s == 3 and k == 5:
                        data["note"] = "hello"
                    event = event_document(descriptor=desc, seq_num=seq, time_s=t0 + seq * 0.05,
                                           data=data,
                                           step_id=None if s == 0 and k < 3 else step)
                    event["attempt"] = attempt
                    event["clock_s"] = 5.0 + seq * 0.05
                    journal.write(event)
            if not (partial and s == 3):
                journal.write(step_done_document(run_start=uid, step_id=step,
                                                 time_s=t0 + seq * 0.05, n_events=50,
                                                 attempt=1 if s == 1 else 0))
        journal.write(stop_document(run_start=uid, time_s=t0 + 100, exit_status="success"))
    if torn:
        with open(run_dir / "journal.jsonl", "ab") as f:
            f.write(b'{"type":"event","desc')
    return run_dir


@pytest.fixture
def chain(tmp_path: Path) -> Path:
    tricky_run(tmp_path, "runA", partial=True)
    return tricky_run(tmp_path, "runB", resumes=("runA",), t0=2000.0, torn=True)


def test_streamed_table_equals_the_in_memory_table(chain: Path) -> None:
    legacy = validate_measurement_table(journal_table(chain))
    for batch_rows in (33, 100_000):
        streamed = pd.concat(list(iter_table_batches(chain, batch_rows=batch_rows)),
                             ignore_index=True)
        pd.testing.assert_frame_equal(legacy, streamed)
    assert len(legacy) == 350 and set(legacy["run_uid"]) == {"runA", "runB"}
    assert legacy["flag"].dtype == object and legacy["rx_servo_deg"].isna().all()


@pytest.mark.parametrize("suffix", [".parquet", ".csv"])
def test_export_out_file_is_unchanged_by_streaming(chain: Path, tmp_path: Path,
                                                   suffix: str) -> None:
    legacy, streamed = tmp_path / f"legacy{suffix}", tmp_path / f"streamed{suffix}"
    write_measurement_table(journal_table(chain), legacy)
    assert export_run(chain, streamed) == 350
    if suffix == ".csv":
        assert streamed.read_bytes() == legacy.read_bytes()
    else:
        pd.testing.assert_frame_equal(pd.read_parquet(streamed), pd.read_parquet(legacy))
        assert table_metadata(streamed)["units"]["rssi_dbm"] == "dBm"


def test_two_runs_in_one_dataset(sim_runs: list[Path], tmp_path: Path) -> None:
    root = tmp_path / "ds"
    done = [export_dataset(run, root) for run in sim_runs]
    parts = list_partitions(root)
    assert [(p.campaign, p.run) for p in parts] == sorted(("demo", d.run) for d in done)
    for part, run in zip(parts, sorted(sim_runs, key=lambda r: r.name), strict=True):
        assert part.path == root / "campaign=demo" / f"run={run.name}"
        assert [f.name for f in part.files] == ["part-00000.parquet"]
        # the rows and columns of `daq export`
        expected = validate_measurement_table(journal_table(run))
        got = pd.read_parquet(part.files[0])
        pd.testing.assert_frame_equal(got, expected)
        # units per column (descriptor data keys, then the table schema) and provenance
        meta = table_metadata(part.files[0])
        units = meta["units"]
        assert units["rx_x_m"] == "m" and units["rssi_dbm"] == "dBm" and units["t_s"] == "s"
        assert units["channel_mhz"] == "MHz" and units["route"] == ""
        assert pq.read_schema(part.files[0]).field("rx_heading_deg").metadata[b"units"] == b"deg"
        prov = meta["provenance"]
        journal = run / "journal.jsonl"
        assert prov["run_uid"] == run.name and prov["campaign"] == "demo"
        assert prov["package_version"] == __version__
        assert prov["source_journal"] == str(journal.resolve())
        assert prov["resumes"] == [] and prov["rows"] == len(expected)
        assert prov["chain"][0]["sha256"] == hashlib.sha256(journal.read_bytes()).hexdigest()
    table = read_dataset(root)
    assert len(table) == sum(d.rows for d in done)
    assert set(table["campaign"]) == {"demo"} and set(table["run"]) == {d.run for d in done}
    # re-exporting replaces the partition: no duplicates, no leftovers
    again = export_dataset(sim_runs[0], root)
    assert again.replaced == (sim_runs[0].name,)
    assert len(read_dataset(root)) == len(table)
    assert sorted(p.name for p in (root / "campaign=demo").iterdir()) == sorted(
        f"run={d.run}" for d in done)


def test_a_resumed_run_supersedes_the_runs_it_resumes(tmp_path: Path) -> None:
    runs = tmp_path / "runs"
    first = tricky_run(runs, "runA", partial=True)
    root = tmp_path / "ds"
    export_dataset(first, root)
    second = tricky_run(runs, "runB", resumes=("runA",), t0=2000.0)
    done = export_dataset(second, root)
    assert done.replaced == ("runA",)
    assert [p.run for p in list_partitions(root)] == ["runB"]
    prov = list_partitions(root)[0].provenance
    assert prov["resumes"] == ["runA"] and [r["uid"] for r in prov["chain"]] == ["runA", "runB"]
    assert len(read_dataset(root)) == len(journal_table(second))
    with pytest.raises(DatasetError, match="part of run runB's partition"):
        export_dataset(first, root)


def test_campaign_names_are_escaped_in_paths(tmp_path: Path) -> None:
    run = tricky_run(tmp_path / "runs", "runX")
    journal = run / "journal.jsonl"
    lines = journal.read_text().splitlines()
    start = json.loads(lines[0])
    start["campaign"] = "basement / east=2"
    journal.write_text("\n".join([json.dumps(start)] + lines[1:]) + "\n")
    root = tmp_path / "ds"
    export_dataset(run, root)
    [part] = list_partitions(root)
    assert part.campaign == "basement / east=2" and "/" not in part.path.parent.name
    assert set(read_dataset(root)["campaign"]) == {"basement / east=2"}


def test_export_cli(chain: Path, tmp_path: Path) -> None:
    runner = CliRunner()
    root = tmp_path / "ds"
    result = runner.invoke(main, ["export", str(chain), "--dataset", str(root)])
    assert result.exit_code == 0, result.output
    assert json.loads(result.output)["rows"] == 350
    both = runner.invoke(main, ["export", str(chain), "--dataset", str(root), "--out", "x.csv"])
    assert both.exit_code != 0 and "exactly one of --out FILE and --dataset DIR" in both.output


def test_streamed_export_memory_is_bounded_per_sample(tmp_path: Path) -> None:
    n = 300_000
    write_synthetic_journal(tmp_path / "runs" / "warmup" / "journal.jsonl", 2_000)
    write_synthetic_journal(tmp_path / "runs" / "big" / "journal.jsonl", n)
    out = subprocess.run([sys.executable, "-c", EXPORT_PROBE, str(tmp_path / "runs"),
                          str(tmp_path / "ds")], capture_output=True, text=True, check=True)
    probe = json.loads(out.stdout)
    assert probe["rows"] == n
    per_sample = (probe["peak"] - probe["base"]) / n
    # A table built in memory takes several KB per sample (row dicts, then frames); the stream
    # holds one batch of 100k rows whatever the journal's length.
    assert per_sample <= 1024, f"{per_sample:.0f} bytes per sample above the baseline"
