"""End to end on the simulators: the real drivers over inproc:// pipes, on virtual time.

A small survey and a small sweep run to completion; kill -9 mid-run then resume gives every
step exactly once; Ctrl-C to the process group pauses at a checkpoint and the run resumes; a
device that does not answer stops the run before anything moves; devices lost mid-run end it
with a stop document. Nothing here depends on how fast the machine is: interruptions happen at
fixed points of the run (after so many samples of a step), not after so much wall time.
"""

from __future__ import annotations

import json
import signal
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from daq.campaign.launch import _robots, resume_campaign, run_campaign
from daq.campaign.robot import DeviceNotResponding
from daq.campaign.runner import RunEngine
from daq.campaign.simulate import SimulatedWorld
from daq.campaign.spec import parse_campaign
from daq.clock import VirtualClock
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

# Runs the CLI in a child process that interrupts itself at a fixed point: once `AFTER` samples
# of step `STEP` are journaled, it does `ACTION` (SIGKILL itself, or SIGINT its process group).
CHILD = """
import os, signal, sys
from daq.campaign import runner
original = runner.RunEngine._record
seen = {"n": 0, "fired": False}
def record(self, samples, step, attempt, **kw):
    n = original(self, samples, step, attempt, **kw)
    if step.step_id == STEP and not seen["fired"]:
        seen["n"] += n
        if seen["n"] >= AFTER:
            seen["fired"] = True
            ACTION
    return n
runner.RunEngine._record = record
from daq.cli import main
sys.argv = ["daq", *sys.argv[1:]]
main()
"""


def write(tmp_path: Path, name: str, text: str) -> Path:
    path = tmp_path / name
    path.write_text(text)
    return path


def test_survey_on_simulators(tmp_path: Path) -> None:
    campaign = write(tmp_path, "survey.yaml", SURVEY)
    result = run_campaign(campaign, tmp_path / "runs", sim=True,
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
    result = run_campaign(campaign, tmp_path / "runs", sim=True,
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


def _interrupting_cli(step: str, after: int, action: str, *args: str) -> subprocess.Popen[bytes]:
    code = CHILD.replace("STEP", repr(step)).replace("AFTER", str(after)).replace("ACTION", action)
    return subprocess.Popen([sys.executable, "-c", code, *args], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, start_new_session=True)


def _cli(*args: str) -> subprocess.Popen[bytes]:
    return subprocess.Popen([sys.executable, "-c", "from daq.cli import main; main()", *args],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE)


def test_kill_9_then_resume_gives_every_step_once(tmp_path: Path) -> None:
    campaign = write(tmp_path, "survey.yaml", SURVEY)
    runs = tmp_path / "runs"
    # killed with 10 samples of the second step journaled
    proc = _interrupting_cli("b/leg00", 10, "os.kill(os.getpid(), signal.SIGKILL)",
                             "campaign", "run", str(campaign), "--sim", "--out", str(runs),
                             "--no-progress")
    proc.communicate(timeout=300)
    assert proc.returncode == -signal.SIGKILL
    (run_dir,) = [p.parent for p in runs.glob("*/journal.jsonl")]
    first = read_journal(run_dir)  # readable after kill -9 (a torn last line is dropped)
    assert not first.complete
    done_first = first.done_step_ids()
    assert done_first == ["a/leg00"]
    partial = [e for e in first.events("rssi") if e["step_id"] == "b/leg00"]
    assert len(partial) >= 10  # the interrupted step's samples are in the journal...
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
    # ...but not in the table: step b comes from the resumed run only
    assert set(df[df["step_id"] == "b/leg00"]["run_uid"]) == {result.uid}
    assert df["t_s"].is_monotonic_increasing


def test_ctrl_c_pauses_at_checkpoint_then_resume(tmp_path: Path) -> None:
    campaign = write(tmp_path, "survey.yaml", SURVEY)
    runs = tmp_path / "runs"
    # Ctrl-C from a terminal: SIGINT to the whole foreground process group, mid-step b
    proc = _interrupting_cli("b/leg00", 10, "os.killpg(os.getpgid(0), signal.SIGINT)",
                             "campaign", "run", str(campaign), "--sim", "--out", str(runs),
                             "--no-progress")
    out, err = proc.communicate(timeout=300)
    assert proc.returncode == 3, err.decode()  # paused, resumable
    report = json.loads(out.decode().strip().splitlines()[-1])
    assert report["exit_status"] == "abort" and "daq campaign resume" in report["reason"]
    assert report["paused"] is True
    journal = read_journal(report["run_dir"])
    assert journal.complete and journal.stop["exit_status"] == "abort"
    # the step under way when Ctrl-C came finished; the run paused at the next checkpoint
    assert journal.done_step_ids() == ["a/leg00", "b/leg00"]
    again = _cli("campaign", "resume", report["run_dir"], "--no-progress")
    out, err = again.communicate(timeout=300)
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
    clock = VirtualClock()
    world = SimulatedWorld(spec, clock=clock)
    urls = world.start(inproc=True)
    try:
        robots = _robots(spec, clock, urls, {})
        engine = RunEngine(spec, robots, runs_root=tmp_path, clock=clock, handle_signals=False)

        def pull_the_plug() -> None:
            while engine.n_rssi < 20:
                clock.sleep(0.02)
            world.stop()  # every simulated device goes away at once

        clock.thread(pull_the_plug, name="plug").start()
        result = engine.run()
    finally:
        world.stop()
        clock.detach()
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
    spec = parse_campaign(SURVEY.replace("max_suspend_s: 3.0", "max_suspend_s: 60.0"),
                          source="survey.yaml")
    clock = VirtualClock()
    world = SimulatedWorld(spec, clock=clock)
    urls = world.start(inproc=True)
    try:
        robots = _robots(spec, clock, urls, {})
        engine = RunEngine(spec, robots, runs_root=tmp_path, clock=clock, handle_signals=False)
        server = world.pioneers["rx1"]

        def operator() -> None:
            while engine.n_rssi < 20:
                clock.sleep(0.02)
            with server.lock:
                server.model.stop_button = True  # someone presses the robot's STOP button
            clock.sleep(0.3)
            with server.lock:
                server.model.stop_button = False
            journal_file = engine.run_dir / "journal.jsonl"
            while b'"resumed"' not in journal_file.read_bytes():
                clock.sleep(0.02)
            with server.lock:
                server.model.battery_v = 10.4  # then the battery sags
            clock.sleep(0.3)
            with server.lock:
                server.model.battery_v = 12.8  # and is swapped for a charged one

        clock.thread(operator, name="operator").start()
        result = engine.run()
    finally:
        world.stop()
        clock.detach()
    assert result.exit_status == "success", result.reason
    journal = read_journal(result.run_dir)
    reasons = [e["data"]["reason"] for e in journal.events("suspender") if e["data"]["state"] == "suspended"]
    assert any("stop button pressed" in r for r in reasons), reasons
    assert any("battery 10.4 V below 11.0 V" in r for r in reasons), reasons
    assert sorted(journal.done_step_ids()) == ["a/leg00", "b/leg00", "c/leg00", "c/leg01"]
