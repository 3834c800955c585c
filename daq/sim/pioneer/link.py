"""The simulated Pioneer on a link: P2OS framing in, frames out, injected link faults, and the
server that puts a model on TCP, a pty or an in-process pipe (`daq.sim.server`)."""

from __future__ import annotations

from dataclasses import dataclass
from types import TracebackType
from typing import Any, Self

from daq.clock import Clock, RealClock
from daq.protocols.p2os import CommandDecoder
from daq.sim.pioneer.model import PioneerModel
from daq.sim.server import ByteModelServer

__all__ = ["LinkFaults", "PioneerSimServer", "PioneerWire"]


@dataclass
class LinkFaults:
    """Faults injected on the simulated link, for driver tests (change under the server lock).

    ``mute``: send nothing (link loss; the robot keeps running). ``deaf``: drop everything the
    client sends (its commands are lost; the watchdog will trip). ``drop_next``/``corrupt_next``:
    drop, or flip one checksum bit of, the next N outgoing frames. ``hold_until_s``: keep all
    output until this model time, then send it in one burst (a stalling USB-serial adapter).
    ``min_command_gap_s``: lose commands that follow the previous one closer than this many
    real seconds, as ARCOS may (spec: keep 3–5 ms between commands). ``ignore_commands``:
    command numbers dropped unanswered (like AMRISim's ignore option, e.g. {18} for a robot
    that never answers CONFIG).
    """

    mute: bool = False
    deaf: bool = False
    drop_next: int = 0
    corrupt_next: int = 0
    hold_until_s: float | None = None
    min_command_gap_s: float = 0.0
    ignore_commands: frozenset[int] = frozenset()
    frames_dropped: int = 0
    frames_corrupted: int = 0
    commands_lost: int = 0


class PioneerWire:
    """Adapts a PioneerModel to the byte-model server: P2OS framing in, frames out, with
    optional link faults."""

    def __init__(self, model: PioneerModel, *, clock: Clock | None = None) -> None:
        self.model = model
        self.clock: Clock = clock if clock is not None else RealClock()
        self.decoder = CommandDecoder()
        self.faults = LinkFaults()
        self._held: list[bytes] = []
        self._last_cmd_real_s: float | None = None

    @property
    def exit_code(self) -> int | None:
        return self.model.exit_code

    @property
    def drop_client(self) -> bool:
        return self.model.drop_client

    def on_connect(self, now_s: float, *, persistent_link: bool) -> list[bytes]:
        self.decoder.frames.reset()
        return self._filter(self.model.step(now_s), now_s)

    def on_disconnect(self, now_s: float, *, persistent_link: bool) -> None:
        self.model.step(now_s)
        self.decoder.frames.reset()
        self._held = []
        self.model.drop_client = False
        if not persistent_link:
            self.model.close_connection()

    def on_bytes(self, data: bytes, now_s: float) -> list[bytes]:
        out: list[bytes] = []
        if not self.faults.deaf:
            # Link timing (inter-byte timeout, command spacing) is on the link's time base.
            real_s = self.clock.real_s(now_s)
            for cmd in self.decoder.feed(data, real_s):
                gap = self.faults.min_command_gap_s
                last, self._last_cmd_real_s = self._last_cmd_real_s, real_s
                if gap > 0 and last is not None and real_s - last < gap:
                    self.faults.commands_lost += 1
                    continue
                if cmd.command in self.faults.ignore_commands:
                    self.faults.commands_lost += 1
                    continue
                out += self.model.handle(cmd, now_s)
        if not out:
            out = self.model.step(now_s)
        return self._filter(out, now_s)

    def poll(self, now_s: float) -> list[bytes]:
        return self._filter(self.model.step(now_s), now_s)

    def next_due_s(self) -> float | None:
        due = self.model.next_due_s()
        hold = self.faults.hold_until_s
        if hold is not None and (due is None or hold < due):
            return hold
        return due

    def _filter(self, frames: list[bytes], now_s: float) -> list[bytes]:
        f = self.faults
        if f.mute:
            f.frames_dropped += len(frames)
            return []
        out: list[bytes] = []
        for fr in frames:
            if f.drop_next > 0:
                f.drop_next -= 1
                f.frames_dropped += 1
                continue
            if f.corrupt_next > 0:
                f.corrupt_next -= 1
                f.frames_corrupted += 1
                fr = fr[:-1] + bytes((fr[-1] ^ 0x01,))
            out.append(fr)
        if f.hold_until_s is not None:
            if now_s < f.hold_until_s:
                self._held += out
                return []
            f.hold_until_s = None
            out = self._held + out
            self._held = []
        return out


class PioneerSimServer:
    """Serve one PioneerModel on TCP or a pty; a new client may connect after the previous one
    leaves (TCP), and on a pty the robot state survives a client closing the port."""

    def __init__(self, model: PioneerModel, *, clock: Clock | None = None) -> None:
        self.model = model
        self.clock: Clock = clock if clock is not None else RealClock()
        self.wire = PioneerWire(model, clock=self.clock)
        self._server = ByteModelServer(self.wire, clock=self.clock, name="pioneer-sim")

    @property
    def lock(self) -> Any:
        """Hold while reading model state from another thread."""
        return self._server.lock

    @property
    def clients_served(self) -> int:
        return self._server.clients_served

    @property
    def error(self) -> BaseException | None:
        return self._server.error

    @property
    def faults(self) -> LinkFaults:
        """The link faults in force; change them under ``lock`` (or use set_faults)."""
        return self.wire.faults

    def set_faults(self, **changes: Any) -> None:
        """Change link faults, e.g. ``set_faults(mute=True)`` or ``set_faults(corrupt_next=3)``."""
        with self.lock:
            for key, value in changes.items():
                if not hasattr(self.wire.faults, key):
                    raise AttributeError(f"unknown link fault {key!r}")
                setattr(self.wire.faults, key, value)

    def hold_output(self, duration_s: float) -> None:
        """Hold everything the robot sends for ``duration_s`` model seconds, then burst it."""
        with self.lock:
            self.wire.faults.hold_until_s = self.clock.now() + duration_s

    def serve_tcp(self, host: str = "127.0.0.1", port: int = 0) -> tuple[str, int]:
        """Listen in a background thread; returns the bound (host, port)."""
        return self._server.serve_tcp(host, port)

    def serve_pty(self) -> str:
        """Serve on a new pseudo-terminal in a background thread; returns the slave path."""
        return self._server.serve_pty()

    def serve_inproc(self, name: str | None = None) -> str:
        """Serve `inproc://NAME` in this process, on the server's clock; returns the URL."""
        return self._server.serve_inproc(name)

    def url(self) -> str:
        """The transport URL of the running server (socket://host:port or the pty path)."""
        if self._server.address is not None:
            host, port = self._server.address
            return f"socket://{host}:{port}"
        if self._server.pty_path is not None:
            return self._server.pty_path
        if self._server.inproc_url is not None:
            return self._server.inproc_url
        raise RuntimeError("the simulator is not serving yet: call serve_tcp(), serve_pty() or "
                           "serve_inproc()")

    def wait(self, timeout_s: float | None = None) -> bool:
        """Block until the server stops (SIM_EXIT or stop()); True if it stopped."""
        return self._server.wait(timeout_s)

    def stop(self) -> None:
        self._server.stop()

    def snapshot(self) -> dict[str, Any]:
        """Consistent copy of the model state: poses, ticks, connection, watchdog."""
        with self.lock:
            m = self.model
            return {
                "true_pose": m.true_pose,
                "odometry_pose": m.odometry_pose,
                "encoder_ticks": m.encoder_ticks,
                "connected": m.connected,
                "motors_enabled": m.motors_enabled,
                "watchdog_tripped": m.watchdog_tripped,
                "wheel_velocities_mm_s": m.wheel_velocities_mm_s,
                "time_s": m.time_s,
            }

    def __enter__(self) -> Self:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.stop()
