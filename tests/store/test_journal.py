"""Journal writing (flush/fsync policy, disk full), tolerant reading, export and catalog."""

from __future__ import annotations

import io
import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from daq.store.catalog import Catalog
from daq.store.documents import (
    DataKey,
    DocumentError,
    descriptor_document,
    event_document,
    start_document,
    step_done_document,
    stop_document,
)
from daq.store.export import export_run, journal_table
from daq.store.journal import (
    JournalDiskFull,
    JournalError,
    JournalWriter,
    read_journal,
)
from daq.store.load import read_measurement_table

RSSI_KEYS = {
    "rssi_dbm": DataKey("number", "dBm"),
    "rx_x_m": DataKey("number", "m"),
    "rx_y_m": DataKey("number", "m"),
    "tx_x_m": DataKey("number", "m"),
    "tx_y_m": DataKey("number", "m"),
    "route": DataKey("string", ""),
}


def write_run(
    root: Path, uid: str, steps: list[str], *, done: list[str] | None = None,
    resumes: list[str] | None = None, t0: float = 1000.0, stop: bool = True,
) -> Path:
    """A synthetic run: 3 RSSI samples per step; `done` steps get step_done."""
    done = steps if done is None else done
    run_dir = root / uid
    with JournalWriter(run_dir / "journal.jsonl") as journal:
        journal.write(start_document(uid=uid, time_s=t0, campaign="c", step_ids=steps,
                                     resumes=resumes, plan={"kind": "survey"}))
        desc = descriptor_document(run_start=uid, name="rssi", data_keys=RSSI_KEYS, time_s=t0)
        journal.write(desc)
        seq = 0
        for i, step in enumerate(steps):
            for k in range(3):
                seq += 1
                rssi = float("nan") if k == 2 else -50.0 - i
                journal.write(event_document(
                    descriptor=desc, seq_num=seq, time_s=t0 + i + 0.1 * k, step_id=step,
                    data={"rssi_dbm": rssi, "rx_x_m": float(i), "rx_y_m": 0.1 * k,
                          "tx_x_m": 0.0, "tx_y_m": 0.0, "route": "r1"}))
            journal.checkpoint()
            if step in done:
                journal.write(step_done_document(run_start=uid, step_id=step,
                                                 time_s=t0 + i + 0.5, n_events=3))
        if stop:
            journal.write(stop_document(run_start=uid, time_s=t0 + len(steps),
                                        exit_status="success", steps_done=len(done)))
    return run_dir


def test_documents_need_units_and_known_keys() -> None:
    desc = descriptor_document(run_start="u", name="rssi", data_keys=RSSI_KEYS, time_s=0)
    assert desc["data_keys"]["rssi_dbm"]["units"] == "dBm"
    with pytest.raises(DocumentError, match=r"undescribed key\(s\) \['speed'\]"):
        event_document(descriptor=desc, seq_num=1, time_s=0, data={"speed": 1.0})
    with pytest.raises(DocumentError, match="exit_status 'maybe'"):
        stop_document(run_start="u", time_s=0, exit_status="maybe")
    event = event_document(descriptor=desc, seq_num=1, time_s=0,
                           data={"rssi_dbm": np.float64("nan")})
    assert event["data"]["rssi_dbm"] is None


def test_round_trip_and_complete(tmp_path: Path) -> None:
    run = write_run(tmp_path, "run1", ["s0", "s1"])
    journal = read_journal(run)
    assert journal.complete and journal.torn_tail is None
    assert journal.done_step_ids() == ["s0", "s1"]
    assert len(list(journal.events("rssi"))) == 6


def test_torn_last_line_dropped_and_reported(tmp_path: Path) -> None:
    run = write_run(tmp_path, "run1", ["s0", "s1"], stop=False)
    path = run / "journal.jsonl"
    with open(path, "ab") as f:
        f.write(b'{"type":"event","descriptor":"run1/rssi","seq_n')
    journal = read_journal(run)
    assert not journal.complete
    assert journal.torn_tail is not None and journal.torn_tail.startswith('{"type":"event"')
    assert "dropped a torn last line" in journal.problems[0]
    assert journal.done_step_ids() == ["s0", "s1"]


def test_corrupt_middle_line_is_skipped_and_named(tmp_path: Path) -> None:
    run = write_run(tmp_path, "run1", ["s0"])
    path = run / "journal.jsonl"
    lines = path.read_bytes().split(b"\n")
    lines[3] = b"garbage"
    path.write_bytes(b"\n".join(lines))
    journal = read_journal(run)
    assert len(journal.documents) == len([line for line in lines if line]) - 1
    assert journal.done_step_ids() == ["s0"] and journal.complete
    assert any("journal.jsonl:4: skipped an unreadable line" in p for p in journal.problems)


def test_corrupt_first_line_is_an_error(tmp_path: Path) -> None:
    run = write_run(tmp_path, "run1", ["s0"])
    path = run / "journal.jsonl"
    lines = path.read_bytes().split(b"\n")
    lines[0] = b"garbage"
    path.write_bytes(b"\n".join(lines))
    with pytest.raises(JournalError, match=r"journal\.jsonl:1: unreadable journal line"):
        read_journal(run)


def test_missing_journal_is_clear(tmp_path: Path) -> None:
    with pytest.raises(JournalError, match="no journal here"):
        read_journal(tmp_path)


def test_fsync_policy(tmp_path: Path) -> None:
    writer = JournalWriter(tmp_path / "j.jsonl", fsync_interval_s=0.05)
    writer.write({"type": "start", "uid": "u", "time": 0.0, "campaign": "c"})
    # flushed at once: another reader sees it before any fsync
    assert json.loads((tmp_path / "j.jsonl").read_text())["uid"] == "u"
    before = writer.fsyncs
    import time

    # the background thread syncs data older than the interval, with no further write; it does
    # so within about 0.1 s, but a loaded machine may delay the thread, so wait generously
    deadline = time.monotonic() + 30.0
    while writer.fsyncs == before and time.monotonic() < deadline:
        time.sleep(0.01)
    assert writer.fsyncs > before
    writer.checkpoint()
    writer.close()
    writer.close()
    with pytest.raises(JournalError, match="is closed"):
        writer.write({"type": "stop"})


def test_disk_full_is_said(tmp_path: Path) -> None:
    with open("/dev/full", "ab", buffering=0) as full:
        writer = JournalWriter(tmp_path / "j.jsonl", stream=full)
        with pytest.raises(JournalDiskFull, match="disk full .* `daq campaign resume"):
            writer.write({"type": "start", "uid": "u", "time": 0.0, "campaign": "c"})
        with pytest.raises(JournalError):  # /dev/full cannot be fsynced either
            writer.close()
        assert writer.closed


def test_in_memory_stream() -> None:
    buf = io.BytesIO()
    writer = JournalWriter("mem.jsonl", stream=buf)
    writer.write({"type": "start", "uid": "u", "time": 0.0, "campaign": "c"})
    writer.checkpoint()
    assert buf.getvalue().endswith(b"\n")


def test_export_only_done_steps_across_resume(tmp_path: Path) -> None:
    write_run(tmp_path, "old", ["s0", "s1", "s2"], done=["s0"], stop=False)
    new = write_run(tmp_path, "new", ["s1", "s2"], resumes=["old"], t0=2000.0)
    df = journal_table(new)
    assert sorted(set(df["step_id"])) == ["s0", "s1", "s2"]
    assert df.groupby("step_id").size().to_dict() == {"s0": 3, "s1": 3, "s2": 3}
    assert df["t_s"].min() == 0.0 and list(df["run_uid"].unique()) == ["old", "new"]
    assert set(df["run_uid"]) == {"old", "new"}
    assert df["rssi_dbm"].isna().sum() == 3


@pytest.mark.parametrize("fmt", ["parquet", "csv"])
def test_export_files(tmp_path: Path, fmt: str) -> None:
    run = write_run(tmp_path, "r", ["a", "b"])
    out = tmp_path / f"t.{fmt}"
    assert export_run(run, out, fmt=fmt) == 6
    back = read_measurement_table(out)
    direct = read_measurement_table(run)
    pd.testing.assert_frame_equal(back, direct, check_dtype=False)
    with pytest.raises(ValueError, match="must end in"):
        export_run(run, tmp_path / "t.txt", fmt=fmt)


def test_resume_of_missing_run_is_clear(tmp_path: Path) -> None:
    new = write_run(tmp_path, "new", ["s1"], resumes=["gone"])
    with pytest.raises(JournalError, match="resumes run 'gone'"):
        journal_table(new)


def test_catalog_indexes_and_rebuilds(tmp_path: Path) -> None:
    write_run(tmp_path, "20260101-a", ["s0", "s1"])
    write_run(tmp_path, "20260102-b", ["s0", "s1", "s2"], done=["s0"], stop=False, t0=3000.0)
    with Catalog(tmp_path) as catalog:
        assert catalog.refresh() == []
        runs = catalog.runs()
        assert [r.uid for r in runs] == ["20260101-a", "20260102-b"]
        assert runs[0].complete and runs[0].exit_status == "success" and runs[0].n_rssi == 6
        assert not runs[1].complete and runs[1].steps_done == 1 and runs[1].steps_planned == 3
        assert catalog.find("20260102").uid == "20260102-b"
        with pytest.raises(LookupError, match="ambiguous"):
            catalog.find("2026")
        with pytest.raises(LookupError, match="no run 'zzz'"):
            catalog.find("zzz")
        assert [s[0] for s in catalog.steps("20260101-a")] == ["s0", "s1"]
        assert sorted(catalog.runs_with_step("s0")) == ["20260101-a", "20260102-b"]
    (tmp_path / "catalog.sqlite").unlink()
    for extra in tmp_path.glob("catalog.sqlite-*"):
        extra.unlink()
    with Catalog(tmp_path) as catalog:
        catalog.rebuild()
        assert len(catalog.runs()) == 2
        assert catalog.find(str(tmp_path / "20260101-a")).uid == "20260101-a"
