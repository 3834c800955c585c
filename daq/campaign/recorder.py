"""The run engine's journal side: documents written and fsynced, events of every stream, the
sample rows, the stop document. A mixin of `daq.campaign.runner.RunEngine`.
"""


from __future__ import annotations

import math
from typing import Any

from daq import __version__
from daq.campaign.engine_state import EngineState
from daq.campaign.plans import Step, summarize
from daq.campaign.run_state import (
    POSE_KEYS,
    RSSI_KEYS,
    SERVO_KEYS,
    SUSPENDER_KEYS,
)
from daq.store.documents import (
    descriptor_document,
    event_document,
    start_document,
    stop_document,
)
from daq.store.journal import JOURNAL_NAME, JournalError, JournalWriter
from daq.store.sample import RssiSample
from daq.yamlsafe import YamlError, read_yaml_file


class RunRecorder(EngineState):
    """The run engine's journal side: documents written and fsynced, events of every stream, the."""

    def _write(self, doc: dict[str, Any]) -> None:
        assert self._journal is not None
        with self._write_lock:
            self._journal.write(doc)

    def _event(self, stream: str, data: dict[str, Any], *, step_id: str | None,
               attempt: int = 0, time_s: float | None = None,
               clock_s: float | None = None) -> None:
        desc = self._descriptors[stream]
        with self._write_lock:
            self._seq[stream] = self._seq.get(stream, 0) + 1
            doc = event_document(descriptor=desc, seq_num=self._seq[stream],
                                 time_s=self.clock.wall_time() if time_s is None else time_s,
                                 data={k: v for k, v in data.items() if v is not None},
                                 step_id=step_id)
            doc["attempt"] = attempt
            # the run clock's reading (virtual seconds in simulation): what the table's t_s uses
            doc["clock_s"] = self.clock.now() if clock_s is None else float(clock_s)
            assert self._journal is not None
            self._journal.write(doc)

    def _calibration_snapshot(self) -> dict[str, Any]:
        out: dict[str, Any] = {}
        for name, robot in self.spec.robots.items():
            if robot.calibration is None:
                continue
            try:
                out[name] = read_yaml_file(robot.calibration, what="calibration file")
            except YamlError as exc:
                out[name] = {"error": str(exc)}
        return out

    def _open_journal(self) -> None:
        self.run_dir.mkdir(parents=True, exist_ok=True)
        if (self.run_dir / JOURNAL_NAME).exists():
            raise JournalError(f"{self.run_dir} already holds a journal; a run never appends "
                               f"to another run's journal")
        self._journal = JournalWriter(self.run_dir / JOURNAL_NAME,
                                      fsync_interval_s=self.fsync_interval_s)
        summary = summarize(self.spec, self.steps)
        now = self.clock.wall_time()
        self._write(start_document(
            uid=self.uid, time_s=now, campaign=self.spec.name, campaign_yaml=self.spec.yaml_text,
            robots={name: robot.describe() for name, robot in self.robots.items()},
            calibration=self._calibration_snapshot(),
            plan={"kind": self.spec.plan.kind, "n_steps": len(self.steps),
                  "distance_m": summary.distance_m, "estimated_duration_s": summary.duration_s},
            step_ids=[s.step_id for s in self.steps], resumes=self.resumes,
            version=__version__, campaign_file=self.campaign_file,
            clock=self.clock.kind, clock_s=self.clock.now(), time_scale=self.clock.time_scale,
            skipped_step_ids=sorted(self.skip),
            **self.start_extra))
        for name, keys in (("rssi", RSSI_KEYS), ("pose", POSE_KEYS), ("servo", SERVO_KEYS),
                           ("suspender", SUSPENDER_KEYS)):
            desc = descriptor_document(run_start=self.uid, name=name, data_keys=keys, time_s=now)
            self._descriptors[name] = desc
            self._write(desc)
        self._journal.checkpoint()

    def _write_stop(self, exit_status: str, reason: str, steps_done: int) -> None:
        if self._journal is None or self._journal.closed:
            return
        doc = stop_document(
            run_start=self.uid, time_s=self.clock.wall_time(), exit_status=exit_status,
            reason=reason, num_events=dict(self._seq),
            steps_done=steps_done, steps_planned=len(self.steps))
        doc["clock_s"] = self.clock.now()
        self._write(doc)

    def _close_journal(self, problems: list[str]) -> None:
        if self._journal is None:
            return
        try:
            self._journal.close()
        except JournalError as exc:
            problems.append(str(exc))

    def _pose_event(self, name: str, step: Step, attempt: int,
                    target: tuple[float, float]) -> None:
        pose = self._track(name)
        health = self.robots[name].health()
        self._event("pose", {"robot": name, "x_m": pose.x_m, "y_m": pose.y_m,
                             "heading_deg": pose.heading_deg, "battery_v": health.battery_v,
                             "target_x_m": target[0], "target_y_m": target[1]},
                    step_id=step.step_id, attempt=attempt)

    def _sample_row(self, sample: RssiSample, step: Step) -> dict[str, Any]:
        spec = self.spec
        rx = spec.rx_robot
        # robots standing still are where they are now; moving ones where they were at t_s
        at_rest = step.sampling == "stationary"
        rx_pose = self._track(rx.name) if at_rest else self._pose_at(rx.name, sample.t_s)
        row: dict[str, Any] = {
            "rssi_dbm": sample.rssi_dbm,  # NaN for a lost packet: the key is always there
            "rx_x_m": rx_pose.x_m, "rx_y_m": rx_pose.y_m, "rx_heading_deg": rx_pose.heading_deg,
            "rx_z_m": rx.antenna.height_m, "rx_id": rx.name,
            "rx_servo_deg": self._servo_deg.get(rx.name),
            "channel_mhz": sample.channel_mhz if sample.channel_mhz is not None
            else spec.frequency_mhz,
            "seq": sample.seq, "noise_dbm": sample.noise_dbm,
            "route": step.meta.get("route"), "angle_deg": step.meta.get("angle_deg"),
        }
        tx_robot = spec.tx_robot
        if tx_robot is not None:
            tx_pose = (self._track(tx_robot.name) if at_rest
                       else self._pose_at(tx_robot.name, sample.t_s))
            row.update({"tx_x_m": tx_pose.x_m, "tx_y_m": tx_pose.y_m,
                        "tx_heading_deg": tx_pose.heading_deg,
                        "tx_z_m": tx_robot.antenna.height_m, "tx_id": tx_robot.name,
                        "tx_servo_deg": self._servo_deg.get(tx_robot.name),
                        "antenna": f"{tx_robot.antenna.type}/{rx.antenna.type}"})
        else:
            assert spec.transmitter is not None
            tx = spec.transmitter
            row.update({"tx_x_m": tx.position_m[0], "tx_y_m": tx.position_m[1],
                        "tx_z_m": tx.antenna.height_m, "tx_id": tx.id,
                        "antenna": f"{tx.antenna.type}/{rx.antenna.type}"})
        return row

    def _record(self, samples: list[RssiSample], step: Step, attempt: int, *,
                wait_for_pose: bool = False, final: bool = False,
                not_before_s: float = -math.inf) -> int:
        """Journal RSSI samples with the robots' poses at their times.

        With `wait_for_pose` (moving robots) a sample waits until an odometry update later than
        it has arrived, so its position is interpolated, not the last one known; `final`
        flushes whatever waits (the robots are at rest). Samples stamped before `not_before_s`
        (the start of the step's measurement) belong to no step: a lost packet that a later
        packet revealed, or one captured before the robots set off.
        """
        samples = [s for s in samples if s.t_s >= not_before_s]
        if not wait_for_pose:
            ready = list(samples)
        else:
            self._waiting.extend(samples)
            names = [t.robot for t in step.targets]
            if final:
                horizon = math.inf
            else:
                horizon = min((self._history[n][-1].t_s if self._history[n] else -math.inf)
                              for n in names)
            ready = [s for s in self._waiting if s.t_s <= horizon]
            self._waiting = [s for s in self._waiting if s.t_s > horizon]
        for sample in ready:
            self._event("rssi", self._sample_row(sample, step), step_id=step.step_id,
                        attempt=attempt, time_s=self._wall_of(sample.t_s), clock_s=sample.t_s)
        self.n_rssi += len(ready)
        self.n_rssi_heard += sum(1 for sample in ready if not sample.lost)
        return len(ready)

    def _wall_of(self, t_s: float) -> float:
        """Wall time of a sample stamped on the run clock's monotonic scale."""
        return self.clock.wall_time() - (self.clock.now() - t_s)
