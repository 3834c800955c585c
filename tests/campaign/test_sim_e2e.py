"""End to end on the simulators: the real drivers over TCP/pty to a separate world process.

A small survey and a small sweep run to completion; kill -9 mid-run then resume gives every
step exactly once; Ctrl-C pauses at a checkpoint and the run resumes; a device that does not
answer stops the run before anything moves; devices lost mid-run end it with a stop document.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from daq.campaign.launch import _robots, resume_campaign, run_campaign
from daq.campaign.robot import DeviceNotResponding
from daq.campaign.runner import RunEngine
from daq.campaign.simulate import WorldProcess
from daq.campaign.spec import parse_campaign
from daq.clock import RealClock
from daq.store.export import journal_table, run_chain
from daq.store.journal import read_journal

SURVEY = """\
campaign: e2e-survey
floor_plan:
  bounds_m: [0, 0, 8, 6]
  walls: [{points: [[4, 0], [4, 3]], thickness_m: 0.15, attenuation_db_per_m: 40}]
transmitter: {id: ap, position_m: [1, 1], antenna: {height_m: 1.5}}
robots:
  rx1: {role: rx, base: {url: "socket://127.0.0.1:1"}, rssi: {source: serial, url: /dev/null-rssi},
        start_pose: {x_m: 1.5, y_m: 2}}
measurement: {mode: continuous, spacing_wavelengths: 0.25, sample_rate_hz: 20}
suspenders: {link_timeout_s: 2.0, max_suspend_s: 3.0}
sim: {seed: 5, channel: {beta_dbm: -40, eta: 3.0, shadowing: {sigma_db: 2.0, xc_m: 2.0}, fading: {nakagami_m: 3.0}}}
plan:
  kind: survey
  speed_m_s: 0.5
  routes:
    - {name: a, points_m: [[1.5, 2.0], [3.5, 2.0]]}
    - {name: b, points_m: [[3.5, 4.0], [6.5, 4.0]]}
    - {name: c, points_m: [[6.5, 2.0], [6.5, 1.0], [5.0, 1.0]]}
"""

SWEEP = """\
campaign: e2e-sweep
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
plan: {kind: sweep, structure_m: [3.5, 3.5, 4.5, 4.5], angles_deg: [0, 90], step_m: 0.5, standoff_m: 1.0, speed_m_s: 0.5}
"""

SCALE = 15.0  # fast, yet with slack for a loaded machine


def write(tmp_path: Path, name: str, text: str) -> Path:
    path = tmp_path / name
    path.write_text(text)
    return path


def test_survey_on_simulators(tmp_path: Path) -> None:
    campaign = write(tmp_path, "survey.yaml", SURVEY)
    result = run_campaign(campaign, tmp_path / "runs", sim=True, time_scale=SCALE,
                          progress=False, handle_signals=False)
    assert result.exit_status == "success", result.reason
    journal = read_journal(result.run_dir)
    assert journal.complete and journal.done_step_ids() == ["a/leg00", "b/leg00", "c/leg00", "c/leg01"]
    df = journal_table(result.run_dir)
    assert len(df) > 150 and df["rssi_dbm"].notna().mean() > 0.9
    a = df[df["step_id"] == "a/leg00"]
    # on the leg (braking at its end under a loaded machine may overshoot a little)
    assert a["rx_y_m"].between(1.9, 2.1).all() and a["rx_x_m"].between(1.4, 3.7).all()
    # samples are dense along the route: under lambda/4 (3.1 cm) apart on average
    spacing = np.hypot(np.diff(a["rx_x_m"]), np.diff(a["rx_y_m"]))
    assert np.median(spacing) < 0.031
    # the received power falls with distance (path-loss slope near -10 eta = -30 dB/decade)
    d = np.hypot(df["rx_x_m"] - 1.0, df["rx_y_m"] - 1.0)
    slope = np.polyfit(np.log10(d), df["rssi_dbm"].fillna(-100), 1)[0]
    assert -45 < slope < -15
    assert journal.start["sim"] is True and "rx1" in journal.start["device_urls"]


def test_sweep_on_simulators_keeps_antennas_facing(tmp_path: Path) -> None:
    campaign = write(tmp_path, "sweep.yaml", SWEEP)
    result = run_campaign(campaign, tmp_path / "runs", sim=True, time_scale=SCALE,
                          progress=False, handle_signals=False)
    assert result.exit_status == "success", result.reason
    journal = read_journal(result.run_dir)
    servo = [e["data"] for e in journal.events("servo")]
    assert servo and all(abs(s["reported_deg"] - s["target_deg"]) < 1.0 for s in servo)
    df = journal_table(result.run_dir)
    assert df.groupby("step_id").size().eq(5).all()
    # the robots stand on opposite sides of the block, the link crossing it
    at0 = df[df["angle_deg"] == 0.0]
    assert (at0["tx_x_m"] < 3.5).all() and (at0["rx_x_m"] > 4.5).all()
    assert np.allclose(at0["tx_y_m"], at0["rx_y_m"], atol=0.05)
    # facing directional antennas: strong signal through the block (15 + 15 dBi)
    assert at0["rssi_dbm"].median() > -55


def _wait_for_done_steps(run_root: Path, n: int, timeout_s: float) -> Path:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        for journal_file in run_root.glob("*/journal.jsonl"):
            if journal_file.read_bytes().count(b'"type":"step_done"') >= n:
                return journal_file.parent
        time.sleep(0.05)
    raise AssertionError(f"no run reached {n} done steps in {timeout_s} s")


def _cli(*args: str) -> subprocess.Popen[bytes]:
    return subprocess.Popen([sys.executable, "-c", "from daq.cli import main; main()", *args],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE)


def test_kill_9_then_resume_gives_every_step_once(tmp_path: Path) -> None:
    campaign = write(tmp_path, "survey.yaml", SURVEY)
    runs = tmp_path / "runs"
    proc = _cli("campaign", "run", str(campaign), "--sim", "--time-scale", str(SCALE),
                "--out", str(runs), "--no-progress")
    try:
        run_dir = _wait_for_done_steps(runs, 1, 60.0)
        time.sleep(0.2)  # into the next step
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(timeout=10)
    finally:
        if proc.poll() is None:
            proc.kill()
        proc.communicate()
    first = read_journal(run_dir)  # readable after kill -9 (a torn last line is dropped)
    assert not first.complete
    done_first = first.done_step_ids()
    assert 1 <= len(done_first) < 4
    result = resume_campaign(run_dir, progress=False, handle_signals=False)
    assert result.exit_status == "success", result.reason
    assert result.steps_skipped == len(done_first)
    chain = run_chain(result.run_dir)
    assert [j.uid for j in chain] == [first.uid, result.uid]
    union = [s for j in chain for s in j.done_step_ids()]
    assert sorted(union) == ["a/leg00", "b/leg00", "c/leg00", "c/leg01"]  # each exactly once
    df = journal_table(result.run_dir)
    assert sorted(df["step_id"].unique()) == sorted(union)
    assert set(df["run_uid"]) == {first.uid, result.uid}


def test_ctrl_c_pauses_at_checkpoint_then_resume(tmp_path: Path) -> None:
    campaign = write(tmp_path, "survey.yaml", SURVEY)
    runs = tmp_path / "runs"
    proc = _cli("campaign", "run", str(campaign), "--sim", "--time-scale", str(SCALE),
                "--out", str(runs), "--no-progress")
    try:
        _wait_for_done_steps(runs, 1, 60.0)
        proc.send_signal(signal.SIGINT)
        out, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    assert proc.returncode == 1, err.decode()
    report = json.loads(out.decode().strip().splitlines()[-1])
    assert report["exit_status"] == "abort" and "daq campaign resume" in report["reason"]
    journal = read_journal(report["run_dir"])
    assert journal.complete and journal.stop["exit_status"] == "abort"
    assert 1 <= len(journal.done_step_ids()) < 4
    again = _cli("campaign", "resume", report["run_dir"], "--no-progress")
    out, err = again.communicate(timeout=120)
    assert again.returncode == 0, err.decode()
    resumed = json.loads(out.decode().strip().splitlines()[-1])
    assert resumed["exit_status"] == "success"
    assert resumed["steps_done"] + resumed["steps_skipped"] == 4
    assert read_journal(resumed["run_dir"]).start["resumes"] == [journal.uid]


def test_device_not_answering_moves_nothing(tmp_path: Path) -> None:
    campaign = write(tmp_path, "survey.yaml", SURVEY)
    with pytest.raises(DeviceNotResponding, match=r"robot rx1: the base at socket://127\.0\.0\.1:1 does not answer"):
        run_campaign(campaign, tmp_path / "runs", sim=False, progress=False, handle_signals=False)
    assert not (tmp_path / "runs").exists() or not list((tmp_path / "runs").glob("*/journal.jsonl"))


def test_devices_lost_mid_run_end_with_stop_document(tmp_path: Path) -> None:
    spec = parse_campaign(SURVEY, source="survey.yaml")
    world = WorldProcess("survey.yaml", time_scale=SCALE, campaign_text=SURVEY)
    urls = world.start()
    try:
        clock = RealClock(SCALE)
        robots = _robots(spec, clock, urls, {})
        engine = RunEngine(spec, robots, runs_root=tmp_path, clock=clock, handle_signals=False)

        def pull_the_plug() -> None:
            deadline = time.monotonic() + 60
            while time.monotonic() < deadline and engine.n_rssi < 20:
                time.sleep(0.02)
            assert world.proc is not None
            world.proc.kill()

        threading.Thread(target=pull_the_plug, daemon=True).start()
        result = engine.run()
    finally:
        world.stop()
    assert result.exit_status == "fail"
    assert "not cleared within 3 s" in result.reason
    journal = read_journal(result.run_dir)
    assert journal.complete and journal.stop["exit_status"] == "fail"
    states = [e["data"]["state"] for e in journal.events("suspender")]
    assert states[0] == "suspended" and states[-1] == "gave up"


def test_real_run_needs_device_urls(tmp_path: Path) -> None:
    from daq.campaign.spec import SpecError

    campaign = write(tmp_path, "survey.yaml", SURVEY.replace(
        ', rssi: {source: serial, url: /dev/null-rssi}', ''))
    with pytest.raises(SpecError, match=r"survey\.yaml:\d+: robots\.rx1: the rx robot needs rssi"):
        run_campaign(campaign, tmp_path / "runs", sim=False, progress=False, handle_signals=False)


def test_real_servo_needs_a_calibration_table(tmp_path: Path) -> None:
    from daq.campaign.spec import SpecError

    text = SWEEP.replace("start_pose: {x_m: 2.0, y_m: 3.5, heading_deg: 90}, servo: {mount_yaw_deg: 90}",
                         'base: {url: "socket://127.0.0.1:1"}, start_pose: {x_m: 2.0, y_m: 3.5, heading_deg: 90}, '
                         'servo: {url: "/dev/ttyACM0", mount_yaw_deg: 90}')
    campaign = write(tmp_path, "sweep.yaml", text)
    with pytest.raises(SpecError, match=r"robots\.tx1\.servo: a real servo needs its measured pulse-to-angle table"):
        run_campaign(campaign, tmp_path / "runs", sim=False, progress=False, handle_signals=False)


def test_stop_button_and_low_battery_on_the_simulator_suspend_and_resume(tmp_path: Path) -> None:
    from daq.campaign.simulate import SimulatedWorld

    spec = parse_campaign(SURVEY.replace("max_suspend_s: 3.0", "max_suspend_s: 60.0"),
                          source="survey.yaml")
    world = SimulatedWorld(spec, time_scale=SCALE)
    urls = world.start()
    try:
        clock = RealClock(SCALE)
        robots = _robots(spec, clock, urls, {})
        engine = RunEngine(spec, robots, runs_root=tmp_path, clock=clock, handle_signals=False)
        server = world.pioneers["rx1"]

        def operator() -> None:
            deadline = time.monotonic() + 60
            while time.monotonic() < deadline and engine.n_rssi < 20:
                time.sleep(0.02)
            with server.lock:
                server.model.stop_button = True  # someone presses the robot's STOP button
            time.sleep(0.3)
            with server.lock:
                server.model.stop_button = False
            journal_file = engine.run_dir / "journal.jsonl"
            while time.monotonic() < deadline and b'"resumed"' not in journal_file.read_bytes():
                time.sleep(0.02)
            with server.lock:
                server.model.battery_v = 10.4  # then the battery sags
            time.sleep(0.3)
            with server.lock:
                server.model.battery_v = 12.8  # and is swapped for a charged one

        threading.Thread(target=operator, daemon=True).start()
        result = engine.run()
    finally:
        world.stop()
    assert result.exit_status == "success", result.reason
    journal = read_journal(result.run_dir)
    reasons = [e["data"]["reason"] for e in journal.events("suspender") if e["data"]["state"] == "suspended"]
    assert any("stop button pressed" in r for r in reasons), reasons
    assert any("battery 10.4 V below 11.0 V" in r for r in reasons), reasons
    assert sorted(journal.done_step_ids()) == ["a/leg00", "b/leg00", "c/leg00", "c/leg01"]
