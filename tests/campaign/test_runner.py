"""Run-engine control flow on in-process kinematic robots: journal, suspenders, pause, abort,
disk full, devices that do not answer."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pytest

from daq.campaign.plans import expand
from daq.campaign.robot import DeviceNotResponding
from daq.campaign.runner import RunEngine
from daq.campaign.spec import parse_campaign
from daq.clock import VirtualClock
from daq.store.export import journal_table
from daq.store.journal import JournalWriter, read_journal

SURVEY = """\
campaign: unit
floor_plan: {bounds_m: [0, 0, 10, 10]}
transmitter: {id: ap, position_m: [1, 1], antenna: {height_m: 1.5}}
robots:
  rx1: {role: rx, start_pose: {x_m: 2, y_m: 2}}
measurement: {mode: continuous, spacing_wavelengths: 1.0, sample_rate_hz: 20}
suspenders: {low_battery_v: 11.0, resume_battery_v: 11.5, max_suspend_s: 4.0}
plan:
  kind: survey
  speed_m_s: 0.5
  routes:
    - {name: a, points_m: [[2, 2], [4, 2], [4, 3]]}
    - {name: b, points_m: [[5, 3], [6, 3]]}
"""

SWEEP = """\
campaign: unit-sweep
floor_plan: {bounds_m: [0, 0, 10, 10]}
robots:
  tx1: {role: tx, start_pose: {x_m: 3, y_m: 5}, servo: {mount_yaw_deg: 90}, antenna: {type: grid}}
  rx1: {role: rx, start_pose: {x_m: 7, y_m: 5}, servo: {mount_yaw_deg: 90}, antenna: {type: grid}}
measurement: {mode: stop, packets_per_stop: 4, dwell_s: 0.2, sample_rate_hz: 20}
plan: {kind: sweep, structure_m: [4.5, 4.5, 5.5, 5.5], angles_deg: [0, 90], step_m: 0.5, standoff_m: 1.0, speed_m_s: 0.6}
"""


def engine(tmp_path: Path, kinematic_robot: Any, text: str = SURVEY, **kwargs: Any) -> tuple[RunEngine, dict[str, Any]]:
    spec = parse_campaign(text, source="unit.yaml")
    clock = VirtualClock()
    robots: dict[str, Any] = {}
    if spec.tx_robot is None:
        robots["rx1"] = kinematic_robot("rx1", clock, spec.rx_robot.start_xy_m, tx_xy=lambda: (1.0, 1.0))
    else:
        tx = kinematic_robot("tx1", clock, spec.tx_robot.start_xy_m)
        robots["tx1"] = tx
        robots["rx1"] = kinematic_robot("rx1", clock, spec.rx_robot.start_xy_m, tx_xy=lambda: (tx.x, tx.y))
    kwargs.setdefault("handle_signals", False)
    return RunEngine(spec, robots, runs_root=tmp_path, clock=clock, **kwargs), robots


def test_survey_runs_and_journals(tmp_path: Path, kinematic_robot: Any) -> None:
    run, robots = engine(tmp_path, kinematic_robot)
    result = run.run()
    assert result.exit_status == "success", result.reason
    journal = read_journal(result.run_dir)
    assert journal.complete and journal.stop["exit_status"] == "success"
    assert journal.done_step_ids() == ["a/leg00", "a/leg01", "b/leg00"]
    kinds = [d["type"] for d in journal.documents]
    assert kinds[0] == "start" and kinds[1:5] == ["descriptor"] * 4 and kinds[-1] == "stop"
    # every step_done comes after that step's events
    last_event_of: dict[str, int] = {}
    for i, d in enumerate(journal.documents):
        if d["type"] == "event":
            last_event_of[d["step_id"]] = i
        if d["type"] == "step_done":
            assert last_event_of[d["step_id"]] < i
    desc = {d["name"]: d for d in journal.of_type("descriptor")}
    assert desc["rssi"]["data_keys"]["rssi_dbm"]["units"] == "dBm"
    df = journal_table(result.run_dir)
    assert len(df) == result.n_rssi > 20
    leg = df[df["step_id"] == "a/leg00"]
    assert leg["rx_y_m"].between(1.99, 2.01).all() and leg["rx_x_m"].between(1.99, 4.01).all()
    assert (df["tx_x_m"] == 1.0).all() and (df["tx_z_m"] == 1.5).all() and (df["route"].isin(["a", "b"])).all()
    assert robots["rx1"].closed and robots["rx1"].stops >= 1
    assert journal.start["plan"]["n_steps"] == 3 and "campaign_yaml" in journal.start


def test_sweep_aligns_antennas(tmp_path: Path, kinematic_robot: Any) -> None:
    run, robots = engine(tmp_path, kinematic_robot, SWEEP)
    result = run.run()
    assert result.exit_status == "success", result.reason
    journal = read_journal(result.run_dir)
    servo = [e["data"] for e in journal.events("servo")]
    assert {s["robot"] for s in servo} == {"tx1", "rx1"}
    df = journal_table(result.run_dir)
    assert df.groupby("step_id").size().eq(4).all()
    assert set(df["angle_deg"]) == {0.0, 90.0}


def test_low_battery_suspends_and_resumes(tmp_path: Path, kinematic_robot: Any) -> None:
    run, robots = engine(tmp_path, kinematic_robot)
    rx = robots["rx1"]

    def drain_then_charge() -> None:
        while not rx.moving:
            run.clock.sleep(0.005)
        rx.battery_v = 10.5
        run.clock.sleep(0.05)
        rx.battery_v = 12.0

    run.clock.thread(drain_then_charge, name="drain_then_charge").start()
    result = run.run()
    assert result.exit_status == "success", result.reason
    journal = read_journal(result.run_dir)
    states = [e["data"]["state"] for e in journal.events("suspender")]
    assert states[:2] == ["suspended", "resumed"]
    assert "battery 10.5 V below 11.0 V" in next(journal.events("suspender"))["data"]["reason"]
    df = journal_table(result.run_dir)
    # the interrupted attempt is not exported: each step's samples are one clean pass
    assert sorted(set(df["step_id"])) == ["a/leg00", "a/leg01", "b/leg00"]
    assert df["seq"].is_unique


def test_lost_link_that_never_returns_aborts_cleanly(tmp_path: Path, kinematic_robot: Any) -> None:
    run, robots = engine(tmp_path, kinematic_robot)
    rx = robots["rx1"]

    def cut() -> None:
        while not rx.moving:
            run.clock.sleep(0.005)
        rx.link_ok = False

    run.clock.thread(cut, name="cut").start()
    result = run.run()
    assert result.exit_status == "fail"
    assert "link lost" in result.reason and "not cleared within 4 s" in result.reason
    journal = read_journal(result.run_dir)
    assert journal.complete and journal.stop["exit_status"] == "fail"
    assert rx.closed and rx.stops >= 2


def test_lost_link_that_returns(tmp_path: Path, kinematic_robot: Any) -> None:
    run, robots = engine(tmp_path, kinematic_robot)
    rx = robots["rx1"]
    rx.recover_after_s = 1.0

    def cut() -> None:
        while not rx.moving:
            run.clock.sleep(0.005)
        rx.link_ok = False

    run.clock.thread(cut, name="cut").start()
    result = run.run()
    assert result.exit_status == "success", result.reason
    assert len(read_journal(result.run_dir).done_step_ids()) == 3


def test_pause_then_resume_run(tmp_path: Path, kinematic_robot: Any) -> None:
    run, robots = engine(tmp_path, kinematic_robot, pause_handler=lambda: False)
    rx = robots["rx1"]

    def press_ctrl_c() -> None:
        while not rx.moving:
            run.clock.sleep(0.005)
        run._on_sigint(2, None)  # what SIGINT calls

    run.clock.thread(press_ctrl_c, name="press_ctrl_c").start()
    result = run.run()
    assert result.exit_status == "abort" and "daq campaign resume" in result.reason
    first = read_journal(result.run_dir)
    assert first.done_step_ids() == ["a/leg00"]  # the step in progress finished first
    # resume: a new run skipping what is done
    spec = parse_campaign(SURVEY, source="unit.yaml")
    clock = VirtualClock()
    robot = kinematic_robot("rx1", clock, (rx.x, rx.y), tx_xy=lambda: (1.0, 1.0))
    second = RunEngine(spec, {"rx1": robot}, runs_root=tmp_path, clock=clock, handle_signals=False,
                       resumes=[first.uid], skip_step_ids=first.done_step_ids()).run()
    assert second.exit_status == "success" and second.steps_skipped == 1 and second.steps_done == 2
    df = journal_table(second.run_dir)
    assert sorted(set(df["step_id"])) == ["a/leg00", "a/leg01", "b/leg00"]
    assert set(df["run_uid"]) == {first.uid, second.uid}


def test_second_ctrl_c_aborts_mid_step(tmp_path: Path, kinematic_robot: Any) -> None:
    run, robots = engine(tmp_path, kinematic_robot)
    rx = robots["rx1"]

    def press_twice() -> None:
        while not rx.moving:
            run.clock.sleep(0.005)
        run._on_sigint(2, None)
        run._on_sigint(2, None)

    run.clock.thread(press_twice, name="press_twice").start()
    result = run.run()
    assert result.exit_status == "abort" and "second Ctrl-C" in result.reason
    journal = read_journal(result.run_dir)
    assert journal.complete and journal.done_step_ids() == []
    assert rx.stops >= 2


def test_device_not_answering_moves_nothing(tmp_path: Path, kinematic_robot: Any) -> None:
    run, robots = engine(tmp_path, kinematic_robot, SWEEP)
    robots["rx1"].answer_connect = False
    with pytest.raises(DeviceNotResponding, match="no robot responding"):
        run.run()
    assert robots["tx1"].closed and not list(tmp_path.iterdir())
    assert (robots["tx1"].x, robots["tx1"].y) == (3, 5)


def test_disk_full_stops_robots_and_says_so(tmp_path: Path, kinematic_robot: Any, monkeypatch: pytest.MonkeyPatch) -> None:
    class FillingJournal(JournalWriter):
        def write(self, doc: Any) -> None:
            if self.documents_written == 12:  # the disk fills up mid-run
                self._file.close()
                self._file = open("/dev/full", "ab", buffering=0)
            super().write(doc)

    monkeypatch.setattr("daq.campaign.recorder.JournalWriter", FillingJournal)  # opens the journal
    run, robots = engine(tmp_path, kinematic_robot)
    result = run.run()
    assert result.disk_full and result.exit_status is None and "disk full" in result.reason
    assert robots["rx1"].closed
    journal = read_journal(result.run_dir)  # what was written is readable
    assert not journal.complete and len(journal.documents) == 12


def test_steps_expand_once(tmp_path: Path, kinematic_robot: Any) -> None:
    spec = parse_campaign(SURVEY)
    assert len(expand(spec)) == 3


def test_pause_resumes_when_the_operator_says_so(tmp_path: Path, kinematic_robot: Any) -> None:
    asked: list[int] = []

    def operator() -> bool:
        asked.append(1)
        return True

    run, robots = engine(tmp_path, kinematic_robot, pause_handler=operator)
    rx = robots["rx1"]

    def press_ctrl_c() -> None:
        while not rx.moving:
            run.clock.sleep(0.005)
        run._on_sigint(2, None)

    run.clock.thread(press_ctrl_c, name="press_ctrl_c").start()
    result = run.run()
    assert asked == [1] and result.exit_status == "success" and result.steps_done == 3


def test_unexpected_error_still_writes_stop(tmp_path: Path, kinematic_robot: Any) -> None:
    run, robots = engine(tmp_path, kinematic_robot)
    robots["rx1"].read_rssi = lambda: (_ for _ in ()).throw(ZeroDivisionError("reader maths"))
    with pytest.raises(ZeroDivisionError):
        run.run()
    journal = read_journal(run.run_dir)
    assert journal.complete and journal.stop["exit_status"] == "fail"
    assert "ZeroDivisionError: reader maths" in journal.stop["reason"]
    assert robots["rx1"].closed


def test_a_continuous_leg_without_samples_is_done_with_a_warning(tmp_path: Path, kinematic_robot: Any) -> None:
    run, robots = engine(tmp_path, kinematic_robot)
    robots["rx1"].tx_xy = None  # the receiver hears nothing at all
    result = run.run()
    assert result.exit_status == "success", result.reason
    journal = read_journal(result.run_dir)
    done = list(journal.of_type("step_done"))
    # every packet of the legs is a lost sample of its leg: one per packet interval
    assert all(d["n_events"] > 0 for d in done)
    rows = [e["data"] for e in journal.of_type("event") if e.get("descriptor_name", "rssi") == "rssi"
            and "rssi_dbm" in e["data"]]
    assert rows and all(r["rssi_dbm"] is None for r in rows)
    assert all("heard no packet" in d["warning"] for d in done)
    assert [p for p in result.problems if "heard no packet" in p] == [d["warning"] for d in done]
