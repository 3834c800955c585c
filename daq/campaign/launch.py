"""Start a campaign run (on the file's device URLs or on simulators) and resume interrupted ones."""

from __future__ import annotations

import math
from collections.abc import Callable
from pathlib import Path
from typing import Any

from daq.campaign.plans import Step, expand
from daq.campaign.progress import RichProgress, RunProgress
from daq.campaign.robot import Robot
from daq.campaign.robots import LocalRobot
from daq.campaign.runner import RunEngine, RunResult
from daq.campaign.simulate import SimulatedWorld, WorldProcess
from daq.campaign.spec import CampaignSpec, load_campaign, parse_campaign
from daq.clock import Clock, RealClock, VirtualClock
from daq.store.export import chain_summaries
from daq.store.journal import JournalIndex


def _has_servo_table(calibration: str | None) -> bool:
    """Whether the calibration file has a servo: section; a malformed one raises
    `CalibrationError` naming the file and the reason."""
    from daq.devices.servo import NoServoSection, ServoCalibration

    if calibration is None:
        return False
    try:
        ServoCalibration.load(calibration)
    except NoServoSection:
        return False
    return True


RobotFactory = Callable[
    [CampaignSpec, Clock, dict[str, dict[str, str]] | None, dict[str, tuple[float, float, float]]],
    dict[str, Robot]]
"""Builds a run's robots from the spec, its clock, the simulated device URLs (None on real
robots) and start poses; the agent layer supplies one that reaches robots through agents."""


def sped_up_device_options(clock: Clock) -> dict[str, Any]:
    """LocalRobot driver options for simulators on `clock` (a sped-up real clock: agents).

    Reply timeouts are clock seconds; on sped-up simulators keep them >= ~40 ms of real time,
    or scheduling hiccups of a loaded machine read as lost replies (virtual time: unchanged).
    """
    return {"servo_options": {"ack_timeout_s": clock.timeout_s(0.2, min_real_s=0.04),
                              "link_timeout_s": clock.timeout_s(3.0, min_real_s=0.6)},
            "pioneer_options": {"link_timeout_s": clock.timeout_s(8.0, min_real_s=1.6)}}


def local_robots(spec: CampaignSpec, clock: Clock, urls: dict[str, dict[str, str]] | None,
                 start_poses: dict[str, tuple[float, float, float]],
                 names: list[str] | None = None) -> dict[str, Robot]:
    """Robots whose devices this process reaches through the real drivers (or `names` of them)."""
    robots: dict[str, Robot] = {}
    for name, robot in spec.robots.items():
        if names is not None and name not in names:
            continue
        if urls is None and robot.agent_key_file is not None:
            raise spec.error(("robots", name, "base", "url"), "an agent URL: run this campaign "
                             "with `daq campaign run`, which drives robots through their agents")
        device = (urls or {}).get(name, {})
        if urls is None and robot.base_url is None:
            raise spec.error(("robots", name), "base.url is needed to run without --sim")
        if urls is None and robot.servo is not None and robot.servo.url is not None:
            if not _has_servo_table(robot.calibration):
                raise spec.error(("robots", name, "servo"), "a real servo needs its measured "
                                 "pulse-to-angle table: calibration: FILE with a servo: section "
                                 "(see calibration/example-robot.yaml)")
        if urls is None and robot.role == "rx" and robot.rssi_url is None:
            raise spec.error(("robots", name), "the rx robot needs rssi: {source, url} to run "
                             "without --sim")
        pose = start_poses.get(name)
        options = sped_up_device_options(clock) if urls is not None else {}
        local = LocalRobot(
            robot, clock=clock, base_url=device.get("base", robot.base_url),
            start_xy_m=(pose[0], pose[1]) if pose else None,
            start_heading_deg=pose[2] if pose else None,
            link_timeout_s=spec.suspenders.link_timeout_s, **options)
        if urls is not None:  # simulated: only what the world serves
            local.servo_url = device.get("servo")
            local.rssi_url = device.get("rssi")
            local.rssi_source = "serial"
            if robot.role == "rx" and local.rssi_url is None:
                raise RuntimeError(f"the simulated world gave robot {name} no RSSI sensor")
        robots[name] = local
    return robots


_robots = local_robots


def _execute(spec: CampaignSpec, out: str | Path, *, sim: bool, time_scale: float,
             seed: int | None, progress: bool | RunProgress, notes: str, campaign_file: str,
             resumes: list[str] | None = None, skip: list[str] | None = None,
             start_poses: dict[str, tuple[float, float, float]] | None = None,
             handle_signals: bool = True, robot_factory: RobotFactory | None = None,
             steps: list[Step] | None = None,
             next_step: Callable[[Path], Step | None] | None = None) -> RunResult:
    steps = expand(spec) if steps is None else steps
    start_poses = dict(start_poses or {})
    world: WorldProcess | SimulatedWorld | None = None
    urls = None
    clock: Clock
    if sim and not getattr(robot_factory, "serves_agents", False):
        # the whole world in this process, on virtual time: reproducible, as fast as the CPU
        clock = VirtualClock()
        world = SimulatedWorld(spec, clock=clock, seed=seed, start_poses=start_poses or None)
        try:
            urls = world.start(inproc=True)
        except BaseException:
            world.stop()
            clock.detach()
            raise
    elif sim:
        # agents in their own processes reach the devices over TCP and a pty: real time
        clock = RealClock(time_scale)
        base_dir = Path(campaign_file).parent
        world = WorldProcess(campaign_file, time_scale=time_scale, seed=seed,
                             start_poses=start_poses or None, campaign_text=spec.yaml_text,
                             base_dir=base_dir)
        urls = world.start()
    else:
        clock = RealClock()
    try:
        robots = (robot_factory or local_robots)(spec, clock, urls, start_poses)
        if isinstance(progress, RunProgress):
            sink = progress
        else:
            sink = RichProgress() if progress else RunProgress()
        engine = RunEngine(
            spec, robots, runs_root=out, clock=clock, steps=steps, resumes=resumes or [],
            skip_step_ids=skip or [], progress=sink, handle_signals=handle_signals,
            campaign_file=str(Path(campaign_file).resolve()),
            start_extra={"sim": sim, "seed": spec.sim.seed if seed is None else seed,
                         "notes_operator": notes, "device_urls": urls or {}},
            next_step=next_step)
        return engine.run()
    finally:
        if world is not None:
            world.stop()
        if isinstance(clock, VirtualClock):
            clock.detach()


def run_campaign(file: str | Path, out: str | Path, *, sim: bool = False,
                 time_scale: float = 1.0, seed: int | None = None,
                 progress: bool | RunProgress = True, notes: str = "",
                 handle_signals: bool = True, robot_factory: RobotFactory | None = None) -> RunResult:
    """Validate `file`, then run it into `out/<uid>/` (on simulators when `sim`)."""
    spec = load_campaign(file)
    return _execute(spec, out, sim=sim, time_scale=time_scale, seed=seed, progress=progress,
                    notes=notes, campaign_file=str(file), handle_signals=handle_signals,
                    robot_factory=robot_factory)


def _last_poses(chain: list[Any]) -> dict[str, tuple[float, float, float]]:
    """Each robot's last journaled pose (m, m, degrees) over a chain of runs, oldest first."""
    poses: dict[str, tuple[float, float, float]] = {}
    for journal in chain:
        if isinstance(journal, JournalIndex):
            poses.update(journal.last_poses)
            continue
        for event in journal.events("pose"):  # a fully read Journal
            d = event["data"]
            if all(isinstance(d.get(k), (int, float)) for k in ("x_m", "y_m", "heading_deg")):
                poses[d["robot"]] = (float(d["x_m"]), float(d["y_m"]), float(d["heading_deg"]))
    return {k: v for k, v in poses.items() if all(math.isfinite(x) for x in v)}


def resume_campaign(run_dir: str | Path, *, sim: bool | None = None,
                    time_scale: float | None = None, progress: bool | RunProgress = True,
                    handle_signals: bool = True, robot_factory: RobotFactory | None = None) -> RunResult:
    """A new run continuing `run_dir`: skips every step done in it (or in the runs it resumes).

    The robots are assumed to stand where the interrupted run last saw them.
    """
    run_dir = Path(run_dir)
    chain = chain_summaries(run_dir)  # streamed: memory independent of the journals' size
    latest = max(chain, key=lambda j: float(j.start["time"]))
    if latest.path.parent.resolve() != run_dir.resolve():
        raise ValueError(f"{run_dir} was already resumed by {latest.uid}; resume that run instead")
    start = latest.start
    if latest.complete and latest.stop is not None and latest.stop["exit_status"] == "success":
        raise ValueError(f"{run_dir}: run {latest.uid} completed every step; nothing to resume")
    campaign_file = start.get("campaign_file") or str(run_dir / "campaign.yaml")
    spec = parse_campaign(start["campaign_yaml"], source=campaign_file,
                          base_dir=Path(campaign_file).parent)
    steps = expand(spec)
    planned = [s.step_id for s in steps]
    if planned != list(start.get("step_ids", planned)):
        raise ValueError(f"{run_dir}: the campaign expands to different steps than the run "
                         f"recorded; the plan code or its inputs changed")
    done: list[str] = []
    for journal in chain:
        done.extend(journal.done_step_ids())
    use_sim = bool(start.get("sim", False)) if sim is None else sim
    scale = float(start.get("time_scale", 1.0)) if time_scale is None else time_scale
    return _execute(spec, run_dir.parent, sim=use_sim, time_scale=scale, seed=start.get("seed"),
                    progress=progress, notes=f"resumes {latest.uid}",
                    campaign_file=campaign_file, resumes=[latest.uid], skip=done,
                    start_poses=_last_poses(chain), handle_signals=handle_signals,
                    robot_factory=robot_factory)
