"""Shared pytest configuration: hardware tests are opt-in through --device-url."""

from __future__ import annotations

from pathlib import Path

import pytest

DATA_DIR = Path(__file__).parent / "data"


def pytest_addoption(parser: pytest.Parser) -> None:
    parser.addoption(
        "--device-url",
        action="append",
        default=[],
        help="URL of a real device for hardware tests (repeatable), e.g. /dev/ttyUSB0?baud=9600",
    )


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    if config.getoption("--device-url"):
        return
    skip = pytest.mark.skip(reason="hardware test: pass --device-url to run it")
    for item in items:
        if "hardware" in item.keywords:
            item.add_marker(skip)


@pytest.fixture
def data_dir() -> Path:
    """Folder of licensed fixtures (each with its licence note)."""
    return DATA_DIR


@pytest.fixture
def device_urls(request: pytest.FixtureRequest) -> list[str]:
    return list(request.config.getoption("--device-url"))


@pytest.fixture(scope="session")
def sim_runs(tmp_path_factory: pytest.TempPathFactory) -> list[Path]:
    """Two runs of the demo survey (campaigns/demo.yaml) on the simulators, different seeds."""
    from daq.campaign.launch import run_campaign

    campaign = Path(__file__).resolve().parents[1] / "campaigns" / "demo.yaml"
    out = tmp_path_factory.mktemp("sim-runs")
    runs = []
    for seed in (4, 5):
        result = run_campaign(campaign, out, sim=True, seed=seed, progress=False,
                              handle_signals=False)
        assert result.exit_status == "success"
        runs.append(Path(result.run_dir))
    return runs
