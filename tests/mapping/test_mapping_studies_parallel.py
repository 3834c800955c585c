"""Studies as Dask tasks: `daq map study --workers 2` (a real LocalCluster) and `--scheduler` (a
`dask scheduler` and `dask worker` started here) give the same JSON rows as the serial run, and
every unit is a module-level function of picklable arguments that does not depend on the order
in which units run."""

from __future__ import annotations

import json
import pickle
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest
from click.testing import CliRunner

from daq.cli import main
from daq.mapping import studies
from daq.mapping.studies import STUDIES, Unit, run_unit, without_timing


def study_json(directory: Path, name: str) -> str:
    """The study's JSON as written, timing fields removed, as text (so key order counts too)."""
    table = json.loads((directory / f"{name}.json").read_text())
    return json.dumps(without_timing(table))


@pytest.fixture(scope="module")
def serial(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("serial")
    for name in ("coordinated_vs_random", "bcs_vs_tv"):
        result = CliRunner().invoke(main, ["map", "study", name, "--quick", "--out", str(out)])
        assert result.exit_code == 0, result.output
    return out


@pytest.mark.parametrize("name", list(STUDIES))
def test_units_are_module_functions_of_picklable_arguments(name: str) -> None:
    plan = STUDIES[name](0, True)
    assert plan.units
    for unit in plan.units.values():
        # workers import the function by name; plain pickle proves nothing travels by value
        assert unit.fn.__module__ == "daq.mapping.studies"
        assert getattr(studies, unit.fn.__qualname__) is unit.fn
        assert pickle.loads(pickle.dumps(unit)) == unit


def test_units_do_not_depend_on_the_order_they_run_in() -> None:
    plan = STUDIES["coordinated_vs_random"](3, True)
    units = list(plan.units.values())
    forward = [u() for u in units]
    backward = [u() for u in reversed(units)][::-1]
    assert forward == backward


def blas_threads() -> int:
    from threadpoolctl import threadpool_info

    return max(i["num_threads"] for i in threadpool_info() if i["user_api"] == "blas")


def test_a_unit_runs_with_a_single_threaded_blas_in_any_process() -> None:
    assert Unit(blas_threads)() == 1


def test_workers_2_equals_serial(serial: Path, tmp_path: Path) -> None:
    result = CliRunner().invoke(
        main, ["map", "study", "coordinated_vs_random", "--quick", "--workers", "2", "--out",
              str(tmp_path)]
    )
    assert result.exit_code == 0, result.output
    assert json.loads(result.output)["study"] == "coordinated_vs_random"
    assert study_json(tmp_path, "coordinated_vs_random") == study_json(
        serial, "coordinated_vs_random")
    assert (tmp_path / "coordinated_vs_random.png").stat().st_size > 1000


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def stop(proc: subprocess.Popen[bytes]) -> None:
    if proc.poll() is None:
        proc.terminate()
        try:
            proc.wait(timeout=15)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(timeout=5)


def test_named_scheduler_equals_serial(serial: Path, tmp_path: Path) -> None:
    from distributed import Client

    address = f"tcp://127.0.0.1:{free_port()}"
    logs = (tmp_path / "scheduler.log").open("wb"), (tmp_path / "worker.log").open("wb")
    procs: list[subprocess.Popen[bytes]] = []
    try:
        procs.append(subprocess.Popen(
            [sys.executable, "-m", "distributed.cli.dask_scheduler", "--host", "127.0.0.1",
             "--port", address.rsplit(":", 1)[1], "--no-dashboard"],
            stdout=logs[0], stderr=subprocess.STDOUT))
        procs.append(subprocess.Popen(
            [sys.executable, "-m", "distributed.cli.dask_worker", address, "--nworkers", "2",
             "--nthreads", "1", "--no-dashboard"],
            stdout=logs[1], stderr=subprocess.STDOUT))
        with Client(address, timeout="60s") as observer:
            observer.wait_for_workers(2, timeout=60)
            workers = set(observer.scheduler_info()["workers"])
            observer.get_task_stream()  # starts recording on the scheduler
            since = time.time()
            result = CliRunner().invoke(
                main,
                ["map", "study", "bcs_vs_tv", "--quick", "--scheduler", address,
                 "--out", str(tmp_path / "out")],
            )
            assert result.exit_code == 0, result.output
            ran = [t for t in observer.get_task_stream(start=since)
                   if str(t["key"]).startswith("study-bcs_vs_tv-")]
            # a full-size BCS unit (dense algebra large enough for a threaded BLAS to sum in
            # another order): on a worker exactly as here
            unit = STUDIES["bcs_vs_tv"](0, False).units[(4, "bcs_nmse")]
            assert observer.submit(run_unit, unit, pure=False).result() == unit()
        table = json.loads((tmp_path / "out" / "bcs_vs_tv.json").read_text())
        assert len(ran) == table["units"] == len(STUDIES["bcs_vs_tv"](0, True).units)
        assert {t["worker"] for t in ran} == workers  # both worker processes took units
        assert study_json(tmp_path / "out", "bcs_vs_tv") == study_json(serial, "bcs_vs_tv")
    finally:
        for proc in reversed(procs):
            stop(proc)
        for log in logs:
            log.close()


def test_workers_and_scheduler_together_is_a_usage_error(tmp_path: Path) -> None:
    both = CliRunner().invoke(
        main, ["map", "study", "sparsity", "--workers", "2", "--scheduler", "tcp://127.0.0.1:1",
               "--out", str(tmp_path)])
    assert both.exit_code == 2 and "--workers" in both.output


def test_serial_run_starts_no_cluster(tmp_path: Path) -> None:
    args = ["map", "study", "lemmas", "--quick", "--out", str(tmp_path)]
    code = (
        "import sys; from click.testing import CliRunner; from daq.cli import main; "
        f"r = CliRunner().invoke(main, {args!r}); assert r.exit_code == 0, r.output; "
        "print('distributed' in sys.modules)"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"
    assert (tmp_path / "lemmas.json").exists()
