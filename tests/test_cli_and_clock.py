"""The command-line entry point and the clock abstraction."""

from __future__ import annotations

import subprocess
import sys

import click
import pytest
from click.testing import CliRunner

from daq.cli import COMMANDS, main
from daq.cli.sim import SIM_COMMANDS, sim
from daq.clock import ManualClock, RealClock


def test_version_prints() -> None:
    result = CliRunner().invoke(main, ["--version"])
    assert result.exit_code == 0
    assert "daq" in result.output


def test_every_registered_group_is_named() -> None:
    assert {"sim", "pioneer", "campaign", "analyze", "map"} <= set(COMMANDS)


@pytest.mark.parametrize("group, lazy", [(main, COMMANDS), (sim, SIM_COMMANDS)])
def test_help_summaries_are_the_commands_own(group: click.Group, lazy: dict) -> None:
    """`--help` lists the registry's summaries without importing the groups: they must say what
    each command's own docstring says."""
    ctx = click.Context(group)
    for name, (_, summary) in lazy.items():
        command = group.get_command(ctx, name)
        assert command is not None
        assert command.get_short_help_str(limit=10_000) == summary, name


def test_top_level_help_imports_no_command_group() -> None:
    code = ("import sys\nfrom click.testing import CliRunner\nfrom daq.cli import main\n"
            "r = CliRunner().invoke(main, ['--help'])\nassert r.exit_code == 0, r.output\n"
            "print(sorted(m for m in sys.modules if m.startswith('daq.cli.')))\n"
            "print('numpy' in sys.modules)\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    modules, numpy_loaded = out.stdout.strip().splitlines()
    assert modules == "[]" and numpy_loaded == "False", out.stdout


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


@pytest.mark.parametrize("flags, level", [([], "WARNING"), (["-v"], "INFO"), (["-vv"], "DEBUG"),
                                          (["-q"], "ERROR")])
def test_global_verbosity_sets_the_log_level(flags: list[str], level: str) -> None:
    import logging

    root = logging.getLogger()
    saved = root.level
    try:
        result = CliRunner().invoke(main, [*flags, "sim", "--help"])
        assert result.exit_code == 0, result.output
        assert logging.getLevelName(root.level) == level
    finally:
        root.setLevel(saved)


def _leaf_commands(group: click.Group, path: list[str]) -> list[tuple[str, click.Command]]:
    out = []
    ctx = click.Context(group)
    for name in group.list_commands(ctx):
        command = group.get_command(ctx, name)
        assert command is not None
        if isinstance(command, click.Group):
            out += _leaf_commands(command, [*path, name])
        else:
            out.append((" ".join([*path, name]), command))
    return out


def _parse(args: list[str]) -> None:
    """Parse `daq ARGS` down to the leaf command without running it (options, types, required);
    a path that does not exist on this machine is the only error let through."""
    command: click.Command = main
    ctx = command.make_context("daq", list(args))
    while isinstance(command, click.Group):
        rest = [*getattr(ctx, "_protected_args", []), *ctx.args]  # the subcommand, then its args
        _, sub, rest = command.resolve_command(ctx, rest)
        assert sub is not None
        command = sub
        try:
            ctx = command.make_context(sub.name, rest, parent=ctx)
        except click.BadParameter as exc:
            if "does not exist" in exc.format_message():
                return
            raise


def test_every_command_shows_examples_that_parse() -> None:
    import shlex

    from daq.cli.examples import EXAMPLES

    leaves = dict(_leaf_commands(main, []))
    assert sorted(set(leaves) - set(EXAMPLES)) == []  # every command has examples
    assert sorted(set(EXAMPLES) - set(leaves)) == []  # and none for a command that is gone
    for path, command in leaves.items():
        assert "Examples:" in (command.epilog or ""), path
        for line in EXAMPLES[path]:
            args = shlex.split(line)
            assert args[0] == "daq" and " ".join(args[1:]).startswith(path), line
            try:
                _parse(args[1:])
            except click.ClickException as exc:
                raise AssertionError(f"{line}: {exc.format_message()}") from exc
