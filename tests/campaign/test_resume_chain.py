"""Resume of a chain of interrupted runs: every journal of the chain counts, exactly once each step,
and a corrupt line in the middle of an old journal is skipped and reported, not fatal."""

from __future__ import annotations

import signal
import subprocess
import sys
from pathlib import Path

from daq.campaign.launch import resume_campaign
from daq.store.export import journal_table, run_chain
from daq.store.journal import read_journal, summarize_journal

SURVEY = """\
campaign: chain-survey
floor_plan:
  bounds_m: [0, 0, 8, 6]
transmitter: {id: ap, position_m: [1, 1], antenna: {height_m: 1.5}}
robots:
  rx1: {role: rx, base: {url: "socket://127.0.0.1:1"}, rssi: {source: serial, url: /dev/null-rssi},
        start_pose: {x_m: 1.5, y_m: 2}}
measurement: {mode: continuous, spacing_wavelengths: 0.25, sample_rate_hz: 20}
sim: {seed: 5, channel: {beta_dbm: -40, eta: 3.0, shadowing: {sigma_db: 2.0, xc_m: 2.0}, fading: {nakagami_m: 3.0}}}
plan:
  kind: survey
  speed_m_s: 0.5
  routes:
    - {name: a, points_m: [[1.5, 2.0], [3.0, 2.0]]}
    - {name: b, points_m: [[3.0, 3.0], [4.5, 3.0]]}
    - {name: c, points_m: [[4.5, 4.0], [6.0, 4.0]]}
    - {name: d, points_m: [[6.0, 2.0], [6.0, 1.0]]}
"""

# the CLI in a child that SIGKILLs itself once `AFTER` samples of step `STEP` are journaled
CHILD = """
import os, signal, sys
from daq.campaign import runner
original = runner.RunEngine._record
seen = {"n": 0}
def record(self, samples, step, attempt, **kw):
    n = original(self, samples, step, attempt, **kw)
    if step.step_id == STEP:
        seen["n"] += n
        if seen["n"] >= AFTER:
            os.kill(os.getpid(), signal.SIGKILL)
    return n
runner.RunEngine._record = record
from daq.cli import main
sys.argv = ["daq", *sys.argv[1:]]
main()
"""


def _killed_at(step: str, *args: str) -> None:
    code = CHILD.replace("STEP", repr(step)).replace("AFTER", "5")
    proc = subprocess.run([sys.executable, "-c", code, *args], capture_output=True, timeout=300)
    assert proc.returncode == -signal.SIGKILL, proc.stderr.decode()[-2000:]


def _newest(runs: Path, known: set[Path]) -> Path:
    (new,) = [p.parent for p in runs.glob("*/journal.jsonl") if p.parent not in known]
    return new


def test_three_journal_chain_resumes_every_step_once(tmp_path: Path) -> None:
    campaign = tmp_path / "survey.yaml"
    campaign.write_text(SURVEY)
    runs = tmp_path / "runs"
    _killed_at("b/leg00", "campaign", "run", str(campaign), "--sim", "--out", str(runs), "--no-progress")
    first = _newest(runs, set())
    _killed_at("c/leg00", "campaign", "resume", str(first), "--no-progress")
    second = _newest(runs, {first})
    assert read_journal(first).done_step_ids() == ["a/leg00"]
    assert read_journal(second).done_step_ids() == ["b/leg00"]
    # a disk fault in the middle of the oldest journal: one event line garbled
    path = first / "journal.jsonl"
    lines = path.read_bytes().split(b"\n")
    victim = next(i for i, line in enumerate(lines) if b'"type":"event"' in line and i > 3)
    lines[victim] = b'{"type":"event","garbled'
    path.write_bytes(b"\n".join(lines))
    summary = summarize_journal(first)
    assert summary.skipped_lines == [victim + 1]
    assert f"journal.jsonl:{victim + 1}: skipped an unreadable line" in summary.problems[0]
    result = resume_campaign(second, progress=False, handle_signals=False)
    assert result.exit_status == "success", result.reason
    chain = run_chain(result.run_dir)
    assert [j.path.parent for j in chain[:2]] == [first, second]
    union = [s for j in chain for s in j.done_step_ids()]
    assert sorted(union) == ["a/leg00", "b/leg00", "c/leg00", "d/leg00"]  # each exactly once
    assert result.steps_skipped == 2
    df = journal_table(result.run_dir)
    assert sorted(df["step_id"].unique()) == sorted(union)
    assert set(df[df["step_id"] == "c/leg00"]["run_uid"]) == {result.uid}


def test_summary_agrees_with_the_full_reader_and_stays_small(tmp_path: Path) -> None:
    """The streamed summary has what the full reader has, in memory that does not grow with events."""
    import json
    import tracemalloc

    from daq.store.documents import (
        DataKey,
        descriptor_document,
        event_document,
        start_document,
        step_done_document,
    )

    def journal_with(n_events: int) -> Path:
        uid = f"u{n_events}"
        run = tmp_path / uid
        lines = [start_document(uid=uid, time_s=1.0, campaign="c", step_ids=["s0", "s1"],
                                plan={"kind": "survey"})]
        rssi = descriptor_document(run_start=uid, name="rssi", time_s=1.0,
                                   data_keys={"rssi_dbm": DataKey("number", "dBm")})
        pose = descriptor_document(run_start=uid, name="pose", time_s=1.0, data_keys={
            "robot": DataKey("string", ""), "x_m": DataKey("number", "m"),
            "y_m": DataKey("number", "m"), "heading_deg": DataKey("number", "deg")})
        lines += [rssi, pose]
        for i in range(n_events):
            step = "s0" if i < n_events // 2 else "s1"
            if i % 2:
                lines.append(event_document(descriptor=rssi, seq_num=i + 1, time_s=1.0 + i,
                                            step_id=step, data={"rssi_dbm": -50.0}))
            else:
                lines.append(event_document(descriptor=pose, seq_num=i + 1, time_s=1.0 + i, step_id=step,
                                            data={"robot": "rx1", "x_m": i * 0.01, "y_m": 1.0,
                                                  "heading_deg": 0.0}))
            if i == n_events // 2 - 1:
                lines.append(step_done_document(run_start=uid, step_id="s0", time_s=2.0, n_events=i + 1))
        run.mkdir()
        (run / "journal.jsonl").write_text("".join(json.dumps(d) + "\n" for d in lines))
        return run

    small, large = journal_with(2_000), journal_with(20_000)
    full = read_journal(small)
    summary = summarize_journal(small)
    assert summary.done_step_ids() == full.done_step_ids() == ["s0"]
    assert summary.n_events == sum(1 for _ in full.of_type("event"))
    assert summary.n_rssi == sum(1 for _ in full.events("rssi"))
    assert summary.last_poses == {"rx1": (19.98, 1.0, 0.0)}
    peaks = []
    for run in (small, large):
        tracemalloc.start()
        summarize_journal(run)
        peaks.append(tracemalloc.get_traced_memory()[1])
        tracemalloc.stop()
    assert peaks[1] < 2 * peaks[0], peaks  # ten times the events, not ten times the memory
