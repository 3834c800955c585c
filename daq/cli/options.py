"""Option values shared by several commands, parsed one way everywhere."""

from __future__ import annotations

import click


def parse_hostport(value: str, param_hint: str = "--tcp") -> tuple[str, int]:
    """`HOST:PORT` (port 0: any free port) -> (host, port); a clear usage error otherwise."""
    host, sep, port = value.rpartition(":")
    if not sep or not host or not port.isdigit() or not 0 <= int(port) <= 65535:
        raise click.BadParameter(f"expected HOST:PORT such as 127.0.0.1:8101, got {value!r}",
                                 param_hint=param_hint)
    return host, int(port)


class CommandError(click.ClickException):
    """A failure printed as one `Error: ...` line with the exit code of its family
    (`daq.errors.exit_code_of`: 2 for configuration, 1 for devices and data)."""

    def __init__(self, message: str, exit_code: int = 1) -> None:
        super().__init__(message)
        # click declares exit_code a ClassVar but reads it from the instance (ClickException.show,
        # BaseCommand.main): one class carries the code of each family
        self.exit_code = exit_code  # type: ignore[misc]


def fail(exc: BaseException, prefix: str = "") -> CommandError:
    """The `CommandError` for a package error (raise it `from exc`)."""
    from daq.errors import exit_code_of

    return CommandError(f"{prefix}{exc}", exit_code_of(exc))
