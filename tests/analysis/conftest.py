"""Fixtures for the analysis tests: seeded channel generators and the Kolakowski BLE table."""

from __future__ import annotations

import importlib.util
from pathlib import Path
from types import ModuleType

import pandas as pd
import pytest

HERE = Path(__file__).parent


def _load(name: str) -> ModuleType:
    spec = importlib.util.spec_from_file_location(f"tests_analysis_{name}", HERE / f"{name}.py")
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.fixture(scope="session")
def sim() -> ModuleType:
    return _load("simdata")


@pytest.fixture(scope="session")
def kolakowski() -> pd.DataFrame:
    return _load("kolakowski").load_table()
