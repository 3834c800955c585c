"""The `daq` command line. Thin: each command group lives in its own module, loaded lazily."""

from __future__ import annotations

import importlib

import click

from daq import __version__

# name -> "module:attribute"; a module is imported only when its command runs (or for --help).
COMMANDS: dict[str, str] = {
    "sim": "daq.cli.sim:sim",
    "pioneer": "daq.cli.pioneer:pioneer",
    "servo": "daq.cli.servo:servo",
    "rssi": "daq.cli.rssi:rssi",
    "beacon": "daq.cli.beacon:beacon",
    "campaign": "daq.cli.campaign:campaign",
    "runs": "daq.cli.runs:runs",
    "export": "daq.cli.runs:export",
    "analyze": "daq.cli.analyze:analyze",
    "calibrate": "daq.cli.calibrate:calibrate",
    "map": "daq.cli.mapping:map_group",
    "agent": "daq.cli.agent:agent",
    "demo": "daq.cli.demo:demo",
}


class LazyGroup(click.Group):
    """A click group whose subcommands are imported on first use."""

    def __init__(self, *args: object, lazy: dict[str, str] | None = None, **kwargs: object) -> None:
        super().__init__(*args, **kwargs)  # type: ignore[arg-type]
        self.lazy = dict(lazy or {})

    def list_commands(self, ctx: click.Context) -> list[str]:
        return sorted(set(super().list_commands(ctx)) | set(self.lazy))

    def get_command(self, ctx: click.Context, cmd_name: str) -> click.Command | None:
        if cmd_name in self.lazy:
            module_name, attr = self.lazy[cmd_name].split(":")
            module = importlib.import_module(module_name)
            command = getattr(module, attr)
            if not isinstance(command, click.Command):
                raise TypeError(f"{self.lazy[cmd_name]} is not a click command")
            return command
        return super().get_command(ctx, cmd_name)

    def invoke(self, ctx: click.Context) -> object:
        """Run the command; a package error that no command turned into a message becomes one,
        with the exit code of its family (`daq.errors.exit_code_of`), instead of a traceback."""
        from daq.errors import DaqError, exit_code_of

        try:
            return super().invoke(ctx)
        except DaqError as exc:
            click.echo(f"Error: {exc}", err=True)
            ctx.exit(exit_code_of(exc))

    def format_commands(self, ctx: click.Context, formatter: click.HelpFormatter) -> None:
        rows = []
        for name in self.list_commands(ctx):
            try:
                command = self.get_command(ctx, name)
            except ImportError as exc:  # listing help must not fail on one broken group
                rows.append((name, f"(unavailable: {exc})"))
                continue
            if command is not None and not command.hidden:
                rows.append((name, command.get_short_help_str(limit=formatter.width - 20)))
        if rows:
            with formatter.section("Commands"):
                formatter.write_dl(rows)


@click.group(cls=LazyGroup, lazy=COMMANDS)
@click.version_option(__version__, prog_name="daq")
def main() -> None:
    """Drivers, simulators and campaigns for wireless channel measurements with mobile robots."""
