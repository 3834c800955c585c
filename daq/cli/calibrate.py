"""`daq calibrate ...`: drive the calibration procedures and write calibration/<robot>.yaml."""

from __future__ import annotations

import dataclasses
import json
import sys
from collections.abc import Callable
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import click

from daq.localization import procedures as proc
from daq.localization.apply import apply_changes, controller_values, plan_changes
from daq.localization.calibration_file import (
    CalibrationFileError,
    OdometryCalibration,
    calibration_path,
    load_or_default,
    save_odometry_calibration,
)
from daq.localization.pilot import PilotConfig, PilotError
from daq.localization.session_log import SessionLog, SessionLogError, session_path
from daq.localization.tracker import TrackerTimeout
from daq.localization.truth import OperatorTruth, SimTruth, TruthError, TruthSource

STEPS = ("gyro_bias", "straight", "rotation", "umbmark")


def _common(f: Callable[..., Any]) -> Callable[..., Any]:
    options = [
        click.option("--url", default=None,
                     help="Robot URL: /dev/ttyUSB0?baud=9600, socket://host:8101, ... (without it, "
                          "--truth sim calibrates a simulator started in this process, on "
                          "virtual time)."),
        click.option("--sim-errors", "sim_errors", type=click.Path(dir_okay=False, exists=True),
                     default=None, help="Without --url: the simulator's errors file (as "
                                        "`daq sim pioneer --errors`)."),
        click.option("--robot", "robot_name", required=True, help="Robot name: the file is <dir>/<robot>.yaml."),
        click.option("--truth", type=click.Choice(["operator", "sim"]), default="operator", show_default=True,
                     help="Ground truth: the operator's tape, or a simulator's SIMSTAT true pose."),
        click.option("--dir", "directory", type=click.Path(file_okay=False), default="calibration",
                     show_default=True, help="Folder of the calibration files."),
        click.option("--time-scale", type=float, default=1.0, show_default=True,
                     help="With --url: match a simulator started with --time-scale."),
        click.option("--speed-mm-s", "--speed", "speed_mm_s", type=float, default=300.0,
                     show_default=True, help="Straight-line speed, mm/s (use the routes' speed)."),
        click.option("--rot-speed-deg-s", "--rot-speed", "rot_speed_deg_s", type=float,
                     default=30.0, show_default=True,
                     help="Turn rate, °/s (use the routes' turn rate)."),
        click.option("--json", "as_json", is_flag=True, help="Print the result as JSON."),
    ]
    for option in reversed(options):
        f = option(f)
    return f


@click.group()
def calibrate() -> None:
    """Calibrate odometry and gyro of a Pioneer, or check it (error per metre of straight)."""


@contextmanager
def _own_simulator(errors_file: str | None) -> Any:
    """A simulated P3-AT in this process on virtual time: (its URL, the clock)."""
    from daq.clock import VirtualClock
    from daq.sim.pioneer import PioneerErrors, PioneerErrorsError, PioneerModel, PioneerSimServer

    try:
        errors = PioneerErrors.from_yaml(errors_file) if errors_file else PioneerErrors()
    except PioneerErrorsError as exc:
        raise click.BadParameter(str(exc), param_hint="--sim-errors") from exc
    clock = VirtualClock()
    server = PioneerSimServer(PioneerModel(errors=errors), clock=clock)
    try:
        yield server.serve_inproc(), clock
    finally:
        server.stop()
        clock.detach()


@contextmanager
def _session(url: str | None, robot_name: str, truth_kind: str, directory: str, time_scale: float,
             speed_mm_s: float, rot_speed_deg_s: float, *, say: Callable[[str], None], seed: int = 0,
             nominal: bool = False, sim_errors: str | None = None) -> Any:
    if url is None:
        if truth_kind != "sim":
            raise click.UsageError("--url is needed (or --truth sim without --url to calibrate "
                                   "a simulator started here)")
        if time_scale != 1.0:
            raise click.UsageError("--time-scale goes with --url: a simulator started here runs "
                                   "on virtual time")
        with _own_simulator(sim_errors) as (own_url, clock):
            with _robot_session(own_url, robot_name, truth_kind, directory, speed_mm_s,
                                rot_speed_deg_s, say=say, seed=seed, nominal=nominal,
                                clock=clock) as out:
                yield out
        return
    if sim_errors is not None:
        raise click.UsageError("--sim-errors goes with a simulator started here (no --url)")
    from daq.clock import RealClock

    with _robot_session(url, robot_name, truth_kind, directory, speed_mm_s, rot_speed_deg_s,
                        say=say, seed=seed, nominal=nominal, clock=RealClock(time_scale)) as out:
        yield out


@contextmanager
def _robot_session(url: str, robot_name: str, truth_kind: str, directory: str, speed_mm_s: float,
                   rot_speed_deg_s: float, *, say: Callable[[str], None], seed: int,
                   nominal: bool, clock: Any) -> Any:
    from daq.localization.link import open_robot  # deferred: `daq calibrate --help` needs no driver

    path = calibration_path(robot_name, directory)
    try:
        robot = open_robot(url, clock)
    except Exception as exc:
        raise click.ClickException(f"cannot connect to {url}: {exc}") from exc
    session = None
    truth: TruthSource | None = None
    try:
        ticks = getattr(robot.config, "ticks_mm", None) or None
        cal = OdometryCalibration(ticks_mm_basis=float(ticks or 138)) if nominal else load_or_default(path, ticks)
        if truth_kind == "sim":
            truth = SimTruth(robot, robot.clock)
        else:
            truth = OperatorTruth(ask=lambda p: click.prompt(p, default="", show_default=False, prompt_suffix=""),
                                  say=say)
        pilot = PilotConfig(speed_mm_s=speed_mm_s, rot_speed_deg_s=rot_speed_deg_s)
        session = proc.Session.start(robot, truth, cal, pilot_config=pilot, say=say, seed=seed)
        yield session, path, robot
    finally:
        if session is not None:
            session.close()
        if isinstance(truth, SimTruth):
            truth.close()
        robot.close()


def _finish(session: proc.Session, path: Path, robot: Any, robot_name: str, apply: bool, yes: bool,
            summary: dict[str, Any], as_json: bool) -> None:
    cfg = robot.config
    cal = controller_values(
        session.calibration,
        rev_count_basis=getattr(cfg, "rev_count", None) or None,
        gyro_cw_basis=getattr(cfg, "gyro_cw", None) or None,
        gyro_ccw_basis=getattr(cfg, "gyro_ccw", None) or None,
    )
    raw = dict(cal.raw)
    raw["controller_before"] = {k: getattr(cfg, k, None) for k in
                                ("ticks_mm", "rev_count", "drift_factor", "gyro_type", "gyro_cw", "gyro_ccw")}
    cal = dataclasses.replace(cal, gyro_type=getattr(cfg, "gyro_type", None), raw=raw)
    save_odometry_calibration(path, cal, robot=robot_name)
    summary["file"] = str(path)
    summary["controller"] = {"ticks_mm": cal.ticks_mm, "rev_count": cal.rev_count, "drift_factor": cal.drift_factor}
    if apply:
        changes = plan_changes(cal, cfg, include_gyro=getattr(cfg, "gyro_type", None) == 2)
        confirm = (lambda _q: True) if yes else (lambda q: click.confirm(q, default=False))
        summary["applied"] = apply_changes(robot, changes, confirm, say=click.echo)
    summary = _plain(summary)
    if as_json:
        click.echo(json.dumps(summary, indent=2))
    else:
        for key, value in summary.items():
            click.echo(f"{key}: {value}")


def _plain(value: Any) -> Any:
    """Numpy scalars in nested results turned into builtins for printing and JSON."""
    if isinstance(value, dict):
        return {k: _plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    if hasattr(value, "item") and callable(value.item):
        return value.item()
    return value


def _step(s: proc.Session, step: str, speed_mm_s: float, rot_speed_deg_s: float,
          params: dict[str, Any]) -> dict[str, Any]:
    """Run one procedure of a session; its entries of the printed summary."""
    part: dict[str, Any] = {}
    if step == "gyro_bias":
        r = proc.gyro_bias(s, params["rest_s"])
        part["gyro_bias_counts"] = round(r.bias_counts, 4)
        part["gyro_bias_std_error_counts"] = round(r.std_error_counts, 4)
    elif step == "straight":
        st = proc.straight_test(s, params["distance_mm"], params["runs"], speed_mm_s)
        part["distance_scale"] = round(st.distance_scale, 6)
        part["wheel_ratio_hint_from_lateral_offset"] = round(st.wheel_ratio_hint, 5)
    elif step in ("rotation", "gyro_scale"):
        rr = proc.rotation_test(s, params["turns"], rot_speed_deg_s, rest_s=params["turn_rest_s"],
                                update_wheelbase=step == "rotation")
        if step == "rotation":
            part["wheelbase_mm"] = round(rr.wheelbase_mm, 3)
            part["wheelbase_ccw_cw_mm"] = [round(rr.wheelbase_ccw_mm, 3), round(rr.wheelbase_cw_mm, 3)]
        part["gyro_scale_ccw"] = round(rr.gyro_scale_ccw, 6)
        part["gyro_scale_cw"] = round(rr.gyro_scale_cw, 6)
    elif step == "umbmark":
        for first in (True, False):
            u = proc.umbmark_pass(s, params["side_mm"], params["square_runs"], first_pass=first,
                                  speed_mm_s=speed_mm_s)
            key = "umbmark_pass1" if first else "umbmark_pass2"
            part[key] = {"e_max_syst_mm": round(u.result.e_max_syst_mm, 2),
                         "wheel_ratio_step": round(u.result.wheel_ratio, 6),
                         "wheelbase_ratio_step": round(u.result.wheelbase_ratio, 6)}
        part["wheel_ratio"] = round(s.calibration.wheel_ratio, 6)
        part["wheelbase_mm"] = round(s.calibration.wheelbase_mm, 3)
    elif step == "allan":
        a = proc.allan_run(s, params["duration_s"])
        part["arw_deg_rt_h"] = round(a.arw_deg_rt_s * 60.0, 4)
        part["bias_instability_deg_h"] = round(a.bias_instability_deg_s * 3600.0, 3)
        part["rate_random_walk_deg_s_rt_s"] = a.rrw_deg_s_rt_s
        part["temperature_coeff_counts_per_unit"] = a.temperature_coeff_counts_per_unit
    return part


def _open_log(path: Path, header: dict[str, Any], resume: bool) -> SessionLog:
    try:
        return SessionLog.resume(path, header) if resume else SessionLog.start(path, header)
    except SessionLogError as exc:
        raise click.ClickException(str(exc)) from exc


def _run(steps: list[str], url: str | None, robot_name: str, truth: str, directory: str, time_scale: float,
         speed_mm_s: float, rot_speed_deg_s: float, as_json: bool, apply: bool, yes: bool,
         params: dict[str, Any]) -> None:
    say = (lambda m: click.echo(m, err=True)) if as_json else click.echo
    sim_errors = params.pop("sim_errors", None)
    resume = params.pop("resume", False)
    header = {"robot": robot_name, "steps": steps, "truth": truth, "speed_mm_s": speed_mm_s,
              "rot_speed_deg_s": rot_speed_deg_s, "params": params}
    log = _open_log(session_path(calibration_path(robot_name, directory)), header, resume)
    if resume:
        say(f"resuming {log.path}: {len(log.runs)} measurements and {len(log.done)} procedures "
            "saved")
    try:
        with _session(url, robot_name, truth, directory, time_scale, speed_mm_s, rot_speed_deg_s, say=say,
                      sim_errors=sim_errors) as (s, path, robot):
            s.log = log
            summary: dict[str, Any] = {"robot": robot_name, "truth": truth}
            for step in steps:
                done = log.done.get(step)
                if done is not None:  # finished in the session this one resumes
                    s.adopt(OdometryCalibration.from_mapping(done["calibration"], source=str(log.path)))
                    summary.update(done["summary"])
                    say(f"{step}: done before, taken from {log.path.name}")
                    continue
                part = _step(s, step, speed_mm_s, rot_speed_deg_s, params)
                log.procedure_done(step, s.calibration.to_mapping(), part)
                summary.update(part)
            _finish(s, path, robot, robot_name, apply, yes, summary, as_json)
    except (proc.ProcedureError, TruthError, CalibrationFileError, PilotError, TrackerTimeout) as exc:
        raise click.ClickException(f"{exc}\n{_saved_hint(log)}") from exc
    except (KeyboardInterrupt, click.Abort):
        click.echo(_saved_hint(log), err=True)
        raise
    finally:
        if not (log.runs or log.done) and log.path.exists():
            log.path.unlink()  # nothing measured (no robot, say): nothing to resume
    log.finish()


def _saved_hint(log: SessionLog) -> str:
    if not (log.runs or log.done):
        return "nothing was measured in this session"
    return (f"{len(log.runs)} measurements of this session are saved in {log.path}: run the same "
            "command with --resume to go on from there")


def _procedure_command(name: str, steps: list[str], help_text: str) -> click.Command:
    @calibrate.command(name=name, help=help_text)
    @_common
    @click.option("--apply", "apply", is_flag=True, help="Write TICKSMM/REVCOUNT/DRIFTFACTOR to the controller.")
    @click.option("--yes", is_flag=True, help="Do not ask before writing to the controller.")
    @click.option("--rest-s", type=float, default=30.0, show_default=True, help="Gyro bias rest, s.")
    @click.option("--turn-rest-s", type=float, default=30.0, show_default=True,
                  help="Rest before and after each turn direction (gyro bias; its error × turn time is "
                       "the main gyro-scale error), s.")
    @click.option("--distance-mm", type=float, default=3000.0, show_default=True, help="Straight test length, mm.")
    @click.option("--runs", type=int, default=3, show_default=True, help="Straight runs each way.")
    @click.option("--turns", type=int, default=5, show_default=True, help="Full turns each way.")
    @click.option("--side-mm", type=float, default=2000.0, show_default=True, help="UMBmark square side, mm.")
    @click.option("--square-runs", type=int, default=5, show_default=True, help="UMBmark runs each way per pass.")
    @click.option("--duration-s", type=float, default=7200.0, show_default=True, help="Allan run length, s.")
    @click.option("--resume", is_flag=True,
                  help="Go on with the session saved in <dir>/<robot>.session.jsonl (same command "
                       "and options): measurements taken before are not repeated.")
    def command(url: str | None, robot_name: str, truth: str, directory: str, time_scale: float, speed_mm_s: float,
                rot_speed_deg_s: float, as_json: bool, apply: bool, yes: bool, **params: Any) -> None:
        _run(steps, url, robot_name, truth, directory, time_scale, speed_mm_s, rot_speed_deg_s, as_json, apply,
             yes, params)

    return command


_procedure_command("straight", ["straight"], "Straight-line scale test: distance scale and TicksMM.")
_procedure_command("rotation", ["gyro_bias", "rotation"],
                   "Rotation test: effective wheelbase (skid-steer track) and gyro scale per direction.")
_procedure_command("umbmark", ["umbmark"], "UMBmark bidirectional square, two passes: wheel-diameter ratio and wheelbase.")
_procedure_command("gyro", ["gyro_bias", "gyro_scale"], "Gyro bias at rest and scale per turn direction over N turns.")
_procedure_command("allan", ["allan"], "Gyro Allan deviation at rest (ARW, bias instability) and bias against temperature.")
_procedure_command("all", list(STEPS), "Bias, straight, rotation, two UMBmark passes; writes the calibration file.")


@calibrate.command(name="check")
@_common
@click.option("--n", "n", type=int, default=20, show_default=True, help="Number of random straights.")
@click.option("--length-mm", type=float, default=1000.0, show_default=True, help="Length of each straight, mm.")
@click.option("--limit-mm-per-m", type=float, default=25.0, show_default=True, help="Pass limit, mm per metre.")
@click.option("--seed", type=int, default=0, show_default=True, help="Seed of the random turns.")
@click.option("--nominal", is_flag=True, help="Ignore the calibration file (nominal values: a negative control).")
def check_command(url: str | None, robot_name: str, truth: str, directory: str, time_scale: float,
                  speed_mm_s: float, rot_speed_deg_s: float, as_json: bool, n: int, length_mm: float,
                  limit_mm_per_m: float, seed: int, nominal: bool, sim_errors: str | None) -> None:
    """Drive N random straights on the fused pose and report the error per metre (max, median)."""
    say = (lambda m: click.echo(m, err=True)) if as_json else click.echo
    try:
        with _session(url, robot_name, truth, directory, time_scale, speed_mm_s, rot_speed_deg_s, say=say,
                      seed=seed, nominal=nominal, sim_errors=sim_errors) as (s, _path, _robot):
            res = proc.check(s, n, length_mm, limit_mm_per_m=limit_mm_per_m)
    except (proc.ProcedureError, TruthError, CalibrationFileError, PilotError, TrackerTimeout) as exc:
        raise click.ClickException(str(exc)) from exc
    out = {"robot": robot_name, "n": n, "max_mm_per_m": round(res.max_mm_per_m, 2),
           "median_mm_per_m": round(res.median_mm_per_m, 2), "heading_resets": res.resets,
           "limit_mm_per_m": limit_mm_per_m, "passed": res.passed,
           "errors_mm": [round(e, 2) for e in res.errors_mm]}
    if as_json:
        click.echo(json.dumps(out, indent=2))
    else:
        verdict = "PASS" if res.passed else "FAIL"
        click.echo(f"{verdict}: max {out['max_mm_per_m']} mm/m, median {out['median_mm_per_m']} mm/m over {n} "
                   f"straights of {length_mm:.0f} mm ({res.resets} heading resets), limit {limit_mm_per_m} mm/m")
    if not res.passed:
        sys.exit(1)


@calibrate.command(name="drift-sign")
@_common
@click.option("--distance-mm", type=float, default=5000.0, show_default=True, help="Straight length, mm.")
def drift_sign_command(url: str | None, robot_name: str, truth: str, directory: str, time_scale: float,
                       speed_mm_s: float, rot_speed_deg_s: float, as_json: bool, distance_mm: float,
                       sim_errors: str | None) -> None:
    """Check the DriftFactor sign on this firmware: a straight with 0, then with the computed value."""
    say = (lambda m: click.echo(m, err=True)) if as_json else click.echo
    try:
        with _session(url, robot_name, truth, directory, time_scale, speed_mm_s, rot_speed_deg_s,
                      say=say, sim_errors=sim_errors) as (s, path, robot):
            cal = controller_values(s.calibration, rev_count_basis=None)
            if cal.drift_factor is None or cal.drift_factor == 0:
                raise click.ClickException(f"{path}: no wheel ratio calibrated yet (run daq calibrate umbmark)")
            res = proc.drift_factor_sign_check(s, cal.drift_factor, distance_mm, speed_mm_s)
            save_odometry_calibration(path, res.calibration, robot=robot_name)
    except (proc.ProcedureError, TruthError, CalibrationFileError, PilotError, TrackerTimeout) as exc:
        raise click.ClickException(str(exc)) from exc
    out = {"robot": robot_name, "y_end_zero_mm": round(res.y_end_zero_mm, 1),
           "y_end_formula_mm": round(res.y_end_formula_mm, 1), "sign": res.sign, "drift_factor": res.drift_factor,
           "file": str(path)}
    click.echo(json.dumps(out, indent=2) if as_json else
               f"DriftFactor sign {'confirmed' if res.sign > 0 else 'flipped'}: using {res.drift_factor} "
               f"(lateral {out['y_end_zero_mm']} mm with 0, {out['y_end_formula_mm']} mm with the formula)")
