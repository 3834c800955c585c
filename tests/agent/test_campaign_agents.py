"""A coordinated sweep run by the supervisor through two agents on loopback (`--sim --agents`)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from daq.agent.keys import generate_key_file
from daq.campaign.spec import SpecError, parse_campaign
from daq.store.export import journal_table
from daq.store.journal import read_journal

SWEEP = """\
campaign: agents-sweep
floor_plan:
  bounds_m: [0, 0, 8, 8]
  obstacles: [{name: block, polygon: [[3.5, 3.5], [4.5, 3.5], [4.5, 4.5], [3.5, 4.5]], attenuation_db_per_m: 20}]
robots:
  tx1: {role: tx, start_pose: {x_m: 2.0, y_m: 3.5, heading_deg: 90}, servo: {mount_yaw_deg: 90},
        antenna: {type: grid, gain_dbi: 15, beamwidth_deg: 21, height_m: 0.5}}
  rx1: {role: rx, start_pose: {x_m: 6.0, y_m: 3.5, heading_deg: 90}, servo: {mount_yaw_deg: 90},
        antenna: {type: grid, gain_dbi: 15, beamwidth_deg: 21, height_m: 0.5}}
measurement: {mode: stop, packets_per_stop: 5, dwell_s: 0.2, sample_rate_hz: 20}
sim: {seed: 6, channel: {beta_dbm: -40, eta: 2.0, shadowing: {sigma_db: 0.0}, fading: {nakagami_m: null}}}
plan: {kind: sweep, structure_m: [3.5, 3.5, 4.5, 4.5], angles_deg: [0], step_m: 0.5, standoff_m: 1.0, speed_m_s: 0.5}
"""


def test_sweep_through_two_agents_on_loopback(tmp_path: Path) -> None:
    campaign = tmp_path / "sweep.yaml"
    campaign.write_text(SWEEP)
    runs = tmp_path / "runs"
    result = subprocess.run(
        [sys.executable, "-m", "daq.cli", "campaign", "run", str(campaign), "--sim", "--agents",
         "--time-scale", "10", "--out", str(runs), "--no-progress"],
        capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, result.stdout + result.stderr
    (run_dir,) = [p.parent for p in runs.glob("*/journal.jsonl")]
    journal = read_journal(run_dir)
    assert journal.complete and journal.stop["exit_status"] == "success"
    # both robots were reached through agents, not through local drivers
    robots = {r["name"]: r for r in journal.start["robots"]} if isinstance(journal.start["robots"], list) \
        else journal.start["robots"]
    assert all("agent_url" in robots[name] for name in ("tx1", "rx1")), robots
    servo = [e["data"] for e in journal.events("servo")]
    assert servo and all(abs(s["reported_deg"] - s["target_deg"]) < 1.0 for s in servo)
    df = journal_table(run_dir)
    assert df.groupby("step_id").size().eq(5).all()
    # opposite sides of the block, on one line across it, antennas facing: a strong signal
    assert (df["tx_x_m"] < 3.5).all() and (df["rx_x_m"] > 4.5).all()
    assert np.allclose(df["tx_y_m"], df["rx_y_m"], atol=0.06)
    assert df["rssi_dbm"].median() > -55


def test_agent_urls_need_a_key_file(tmp_path: Path) -> None:
    text = SWEEP.replace("tx1: {role: tx,", "tx1: {role: tx, base: {url: 'mavlink+udp://127.0.0.1:14561'},")
    with pytest.raises(SpecError, match=r"robots\.tx1\.base: an agent URL needs key_file"):
        parse_campaign(text, source="sweep.yaml", base_dir=tmp_path)
    generate_key_file(tmp_path / "k.key")
    text = SWEEP.replace("tx1: {role: tx,",
                         "tx1: {role: tx, base: {url: 'mavlink+udp://127.0.0.1:14561', key_file: k.key},")
    spec = parse_campaign(text, source="sweep.yaml", base_dir=tmp_path)
    assert spec.robots["tx1"].agent_key_file == str(tmp_path / "k.key")


def test_agents_flag_needs_sim(tmp_path: Path) -> None:
    campaign = tmp_path / "sweep.yaml"
    campaign.write_text(SWEEP)
    result = subprocess.run([sys.executable, "-m", "daq.cli", "campaign", "run", str(campaign), "--agents",
                             "--out", str(tmp_path / "runs")], capture_output=True, text=True, timeout=60)
    assert result.returncode == 2 and "--agents goes with --sim" in result.stderr


def _journal_text(runs: Path) -> str:
    return "".join(p.read_text() for p in runs.glob("*/journal.jsonl"))


def test_link_cut_and_restore_suspends_then_resumes(tmp_path: Path) -> None:
    """Freeze tx1's agent (its link goes silent) for a while mid-run: the simulated base stops on
    its own watchdog, the supervisor suspends the run, and resumes once the agent answers again."""
    import os
    import signal
    import time

    campaign = tmp_path / "sweep.yaml"
    campaign.write_text(SWEEP.replace("angles_deg: [0]", "angles_deg: [0, 90]"))
    runs = tmp_path / "runs"
    proc = subprocess.Popen(
        [sys.executable, "-m", "daq.cli", "campaign", "run", str(campaign), "--sim", "--agents",
         "--time-scale", "10", "--out", str(runs), "--no-progress"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 120
        while _journal_text(runs).count('"type":"step_done"') < 1:
            assert time.monotonic() < deadline and proc.poll() is None, "no step finished"
            time.sleep(0.05)
        # this run's own agent (its parent is our campaign process; other tests run agents too)
        found = subprocess.run(["pgrep", "-P", str(proc.pid), "-f", "agent serve --config .*tx1-agent.yaml"],
                               capture_output=True, text=True).stdout.split()
        assert found, "tx1's agent process not found"
        agent_pid = int(found[0])
        os.kill(agent_pid, signal.SIGSTOP)
        try:
            while '"state":"suspended"' not in _journal_text(runs).replace(" ", ""):
                assert time.monotonic() < deadline and proc.poll() is None, "the run did not suspend"
                time.sleep(0.05)
        finally:
            os.kill(agent_pid, signal.SIGCONT)
        out, err = proc.communicate(timeout=240)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    assert proc.returncode == 0, out + err
    text = _journal_text(runs).replace(" ", "")
    assert '"state":"resumed"' in text
    (run_dir,) = [p.parent for p in runs.glob("*/journal.jsonl")]
    journal = read_journal(run_dir)
    assert journal.stop["exit_status"] == "success"
    assert len(journal.done_step_ids()) == len(set(journal.done_step_ids()))
