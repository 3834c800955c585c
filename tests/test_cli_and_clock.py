"""The command-line entry point and the clock abstraction."""

from __future__ import annotations

import pytest
from click.testing import CliRunner

from daq.cli import COMMANDS, main
from daq.clock import ManualClock, RealClock


def test_version_prints() -> None:
    result = CliRunner().invoke(main, ["--version"])
    assert result.exit_code == 0
    assert "daq" in result.output


def test_every_registered_group_is_named() -> None:
    assert {"sim", "pioneer", "campaign", "analyze", "map"} <= set(COMMANDS)


def test_real_clock_scales_time() -> None:
    clock = RealClock(time_scale=50.0)
    t0 = clock.now()
    clock.sleep(1.0)  # 20 ms of real time
    assert clock.now() - t0 >= 0.99


def test_real_clock_rejects_non_positive_scale() -> None:
    with pytest.raises(ValueError, match="time_scale"):
        RealClock(time_scale=0)


def test_manual_clock_only_moves_when_told() -> None:
    clock = ManualClock()
    assert clock.now() == 0.0
    clock.sleep(2.5)
    clock.advance(0.5)
    assert clock.now() == pytest.approx(3.0)


def test_an_uncaught_package_error_is_a_message_with_its_family_exit_code() -> None:
    import click
    from click.testing import CliRunner

    from daq.cli import main
    from daq.errors import ConfigError, DeviceError

    @click.command("boom")
    @click.argument("kind")
    def boom(kind: str) -> None:
        raise (ConfigError if kind == "config" else DeviceError)(f"{kind} went wrong")

    main.add_command(boom)
    try:
        config = CliRunner().invoke(main, ["boom", "config"])
        device = CliRunner().invoke(main, ["boom", "device"])
    finally:
        main.commands.pop("boom")
    assert (config.exit_code, device.exit_code) == (2, 1)
    assert "Error: config went wrong" in config.output and "Traceback" not in config.output
    assert "Error: device went wrong" in device.output
