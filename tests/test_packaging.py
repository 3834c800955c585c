"""The project as a user installs it: a wheel and an sdist built from the sources, the wheel
installed into a fresh virtual environment outside the checkout, and the commands that read
package data (`daq demo`, `daq agent keygen` / `serve`) run from there."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import sysconfig
import tarfile
import zipfile
from pathlib import Path

import pytest

from daq.agent.robot import AgentRobot
from daq.clock import RealClock
from daq.sim.pioneer import PioneerModel, PioneerSimServer

ROOT = Path(__file__).resolve().parents[1]
PACKAGE_DATA = (
    "daq/py.typed",
    "daq/agent/dialect/daq.xml",
    "daq/examples/campaigns/demo.yaml",
    "daq/examples/calibration/example-robot.yaml",
    "daq/firmware/Makefile",
    "daq/firmware/src/servo_logic.c",
    "daq/firmware/sim/harness.c",
    "daq/firmware/dialect/make_dialect.py",
)


def _source_files() -> list[str]:
    if not (ROOT / ".git").exists():
        # an unpacked sdist has no list of its sources; CI always runs on a clone
        assert os.environ.get("CI") != "true", "CI must run on a git checkout"
        pytest.skip("needs a git checkout to know which files are the sources")
    out = subprocess.run(["git", "ls-files", "-z"], cwd=ROOT, capture_output=True, check=True)
    return [f for f in out.stdout.decode().split("\0") if f]


@pytest.fixture(scope="module")
def dist(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    """(wheel, sdist) built by the PEP 517 backend from a copy of the tracked sources."""
    src = tmp_path_factory.mktemp("src")
    for name in _source_files():
        target = src / name
        target.parent.mkdir(parents=True, exist_ok=True)
        shutil.copy2(ROOT / name, target, follow_symlinks=False)
    out = tmp_path_factory.mktemp("dist")
    built = []
    for hook in ("build_wheel", "build_sdist"):  # one process each: the hooks leave state behind
        code = f"import sys\nfrom setuptools import build_meta as b\nprint('BUILT', b.{hook}(sys.argv[1]))\n"
        done = subprocess.run([sys.executable, "-c", code, str(out)], cwd=src,
                              capture_output=True, text=True, timeout=240)
        assert done.returncode == 0, done.stderr[-3000:]
        built += [line.split()[1] for line in done.stdout.splitlines() if line.startswith("BUILT ")]
    wheel_name, sdist_name = built
    return out / wheel_name, out / sdist_name


def test_wheel_and_sdist_carry_the_package_data(dist: tuple[Path, Path]) -> None:
    wheel, sdist = dist
    names = set(zipfile.ZipFile(wheel).namelist())
    missing = [f for f in PACKAGE_DATA if f not in names]
    assert not missing, f"not in the wheel: {missing}"
    assert not any("/firmware/build/" in n for n in names), "build products in the wheel"
    with tarfile.open(sdist) as tar:
        in_sdist = {n.split("/", 1)[1] for n in tar.getnames() if "/" in n}
    missing = [f for f in PACKAGE_DATA if f not in in_sdist]
    assert not missing, f"not in the sdist: {missing}"


def _fresh_venv(tmp_path: Path, wheel: Path) -> Path:
    """A new venv holding only the wheel; its dependencies come from this environment's
    site-packages through a .pth line (so the test needs no network), never this checkout."""
    venv = tmp_path / "venv"
    subprocess.run([sys.executable, "-m", "venv", "--without-pip", str(venv)], check=True)
    python = venv / "bin" / "python"
    subprocess.run([sys.executable, "-m", "pip", "--python", str(python), "install", "-q",
                    "--no-deps", "--no-index", str(wheel)], check=True, timeout=240)
    site = subprocess.run([str(python), "-c", "import sysconfig; print(sysconfig.get_path('purelib'))"],
                          capture_output=True, text=True, check=True).stdout.strip()
    deps = {sysconfig.get_path("purelib"), sysconfig.get_path("platlib")}
    Path(site, "zz-test-dependencies.pth").write_text("\n".join(sorted(deps)) + "\n")
    return venv


def _env() -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "VIRTUAL_ENV")}
    env["PYTHONNOUSERSITE"] = "1"
    return env


def test_installed_wheel_runs_the_demo_and_an_agent(dist: tuple[Path, Path], tmp_path: Path) -> None:
    wheel, _ = dist
    venv = _fresh_venv(tmp_path, wheel)
    daq = venv / "bin" / "daq"
    work = tmp_path / "elsewhere"
    work.mkdir()
    where = subprocess.run([str(venv / "bin" / "python"), "-c", "import daq; print(daq.__file__)"],
                           cwd=work, env=_env(), capture_output=True, text=True, check=True)
    assert str(ROOT) not in where.stdout and str(venv) in where.stdout

    demo = subprocess.run([str(daq), "demo", "--out", "demo", "--seed", "1"], cwd=work, env=_env(),
                          capture_output=True, text=True, timeout=400)
    assert demo.returncode == 0, demo.stderr[-3000:]
    assert (work / "demo" / "report.html").stat().st_size > 0
    assert (work / "demo" / "analysis.json").stat().st_size > 0

    keygen = subprocess.run([str(daq), "agent", "keygen", "--out", "rx1.key"], cwd=work,
                            env=_env(), capture_output=True, text=True, timeout=60)
    assert keygen.returncode == 0, keygen.stderr
    server = PioneerSimServer(PioneerModel(seed=3), clock=RealClock())
    server.serve_tcp("127.0.0.1", 0)
    (work / "rx1-agent.yaml").write_text(
        "system_id: 2\nlisten: udp:127.0.0.1:0\nkey_file: rx1.key\nrobot:\n  name: rx1\n"
        f"  role: rx\n  base: {{url: '{server.url()}'}}\n"
        "  start_pose: {x_m: 1.0, y_m: 2.0, heading_deg: 0.0}\n")
    agent = subprocess.Popen([str(daq), "agent", "serve", "--config", "rx1-agent.yaml"], cwd=work,
                             env=_env(), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    robot = None
    try:
        assert agent.stdout is not None
        line = agent.stdout.readline().strip()
        assert line.startswith("listening on "), (line, agent.stderr.read() if agent.poll() else "")
        scheme, host, port = line.removeprefix("listening on ").split(":")
        robot = AgentRobot("rx1", f"mavlink+{scheme}://{host}:{port}", str(work / "rx1.key"),
                           clock=RealClock())
        robot.connect()
        assert robot.pose().xy_m == pytest.approx((1.0, 2.0), abs=0.01)
    finally:
        if robot is not None:
            robot.close()
        agent.terminate()
        _, err = agent.communicate(timeout=30)
        server.stop()
    assert agent.returncode == 0, err[-3000:]
