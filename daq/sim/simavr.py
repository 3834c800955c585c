"""The servo firmware under simavr: batch runs faster than real time, and a pty bridge.

Both drive the C harnesses built by `make -C firmware sim` (`firmware/sim/batch.c`,
`firmware/sim/pty.c`), which load the production `servo.elf` on an ATmega328P at 16 MHz and
fix simavr's Timer1 mode-14 bug at runtime. Times are simulated microseconds since reset.
"""

from __future__ import annotations

import os
import select
import shutil
import subprocess
import tempfile
import threading
import time
import tty
from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

from daq.errors import DeviceError
from daq.transport.pty import PtyMasterTransport

FIRMWARE_DIR = Path(__file__).resolve().parents[1] / "firmware"  # also `firmware/` in a checkout
DEFAULT_BUILD_DIR = FIRMWARE_DIR / "build"
BYTE_TIME_US = 175.0  # one 8N1 byte at 57 142.9 baud (UBRR 34, U2X)


class SimavrError(DeviceError, RuntimeError):
    """The harness is missing, failed, or printed something we cannot read."""


@dataclass
class BatchResult:
    """What one batch run produced: UART bytes out, OC1A pulses, end state."""

    tx: list[tuple[float, int]] = field(default_factory=list)  # (t_us, byte)
    rx: list[tuple[float, int]] = field(default_factory=list)  # (t_us, byte) as injected
    byte_time_us: float = BYTE_TIME_US  # the UART model's time per byte
    injection_ends_us: list[float] = field(default_factory=list)  # last byte in, per injection
    pulses: list[tuple[float, float]] = field(default_factory=list)  # (t_rise_us, width_us)
    cycles: int = 0
    state: int = 0
    stack_bytes: int = 0
    timer1_fix: str = ""  # "applied" or "skipped"

    def tx_bytes(self, start_us: float = 0.0, end_us: float = float("inf")) -> bytes:
        """The bytes sent between two simulated times (µs)."""
        return bytes(b for t, b in self.tx if start_us <= t < end_us)

    def widths_us(self) -> list[float]:
        return [w for _, w in self.pulses]


def harness_path(name: str, build_dir: Path | None = None) -> Path:
    """Path of a built harness (`sim_batch`, `sim_pty`); raises if it was not built."""
    path = (build_dir or DEFAULT_BUILD_DIR) / name
    if not path.exists():
        raise SimavrError(f"simavr harness {path} not built: run `make -C {FIRMWARE_DIR} sim`")
    return path


def static_end_address(elf: str | Path) -> int:
    """First SRAM address above .data/.bss/.noinit (the `_end` symbol), from avr-nm."""
    nm = shutil.which("avr-nm")
    if nm is None:
        raise SimavrError("avr-nm not found: install binutils-avr")
    out = subprocess.run([nm, str(elf)], capture_output=True, text=True, check=True).stdout
    for line in out.splitlines():
        parts = line.split()
        if len(parts) == 3 and parts[2] == "_end":
            return int(parts[0], 16) & 0xFFFF
    raise SimavrError(f"{elf}: no _end symbol (is it an avr-gcc ELF?)")


def run_batch(
    elf: str | Path,
    duration_ms: float,
    injections: Sequence[tuple[float, bytes]] = (),
    *,
    timer1_fix: bool = True,
    measure_stack: bool = True,
    build_dir: Path | None = None,
    timeout_s: float = 60.0,
) -> BatchResult:
    """Run `elf` for `duration_ms` simulated ms, injecting (t_ms, bytes) on UART0 at line rate."""
    cmd = [str(harness_path("sim_batch", build_dir)), str(Path(elf).resolve()), f"{duration_ms}"]
    if measure_stack:
        cmd += ["--static-end", hex(static_end_address(elf))]
    cmd += [f"{t_ms}:{data.hex()}" for t_ms, data in injections if data]
    env = dict(os.environ)
    if timer1_fix:
        env.pop("SIMAVR_NO_TIMER1_FIX", None)
    else:
        env["SIMAVR_NO_TIMER1_FIX"] = "1"
    # An ELF may name a VCD file in its .mmcu section; simavr writes it into the cwd.
    with tempfile.TemporaryDirectory(prefix="daq-simavr-") as cwd:
        proc = subprocess.run(cmd, capture_output=True, text=True, env=env, cwd=cwd,
                              timeout=timeout_s, check=False)
    if proc.returncode != 0:
        raise SimavrError(f"sim_batch exited {proc.returncode}: {proc.stderr.strip()[-500:]}")
    result = parse_batch_output(proc.stdout)
    position = 0
    for _, data in injections:
        position += len(data)
        if data and position <= len(result.rx):
            result.injection_ends_us.append(result.rx[position - 1][0] + result.byte_time_us)
    return result


def parse_batch_output(text: str) -> BatchResult:
    """Parse the TX/PULSE/FIX/END lines of `sim_batch`; other lines are simavr's chatter."""
    result = BatchResult()
    ended = False
    for line in text.splitlines():
        parts = line.split()
        if not parts:
            continue
        if parts[0] == "TX" and len(parts) == 3:
            result.tx.append((float(parts[1]), int(parts[2])))
        elif parts[0] == "RX" and len(parts) == 3:
            result.rx.append((float(parts[1]), int(parts[2])))
        elif parts[0] == "UART0" and len(parts) == 3:
            result.byte_time_us = max(BYTE_TIME_US, int(parts[2]) / 16.0)
        elif parts[0] == "PULSE" and len(parts) == 3:
            result.pulses.append((float(parts[1]), float(parts[2])))
        elif parts[0] == "FIX" and len(parts) == 3:
            result.timer1_fix = parts[2]
        elif parts[0] == "END" and len(parts) == 4:
            result.cycles, result.state, result.stack_bytes = (int(p) for p in parts[1:])
            ended = True
    if not ended:
        raise SimavrError(f"sim_batch output has no END line: {text[-300:]!r}")
    return result


class SimavrBridge:
    """Serve the firmware on a stable pty of ours, relayed to the `sim_pty` harness's pty.

    The harness runs in real time. `restart()` relaunches it (a node reset, as when a port
    open pulses DTR) while clients keep the same `slave_path`.
    """

    def __init__(self, elf: str | Path, *, build_dir: Path | None = None,
                 ready_timeout_s: float = 10.0) -> None:
        self.elf = Path(elf).resolve()
        if not self.elf.exists():
            raise SimavrError(f"firmware image {self.elf} not found: run `make -C {FIRMWARE_DIR}`")
        self._harness = harness_path("sim_pty", build_dir)
        self._ready_timeout_s = ready_timeout_s
        self._master = PtyMasterTransport()
        self.slave_path = self._master.slave_path
        self._lock = threading.Lock()
        self._proc: subprocess.Popen[bytes] | None = None
        self._cwd: tempfile.TemporaryDirectory[str] | None = None
        self._harness_fd: int | None = None
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        # (monotonic s, "C2R" host->node | "R2C" node->host, bytes), as in the wire-log format
        self.traffic: deque[tuple[float, str, bytes]] = deque(maxlen=100_000)

    def start(self) -> str:
        """Launch the harness and the relay; returns the pty path clients open."""
        self._launch()
        self._thread = threading.Thread(target=self._relay, name="simavr-relay", daemon=True)
        self._thread.start()
        return self.slave_path

    def _launch(self) -> None:
        self._cwd = tempfile.TemporaryDirectory(prefix="daq-simavr-pty-")
        proc = subprocess.Popen([str(self._harness), str(self.elf)], stdout=subprocess.PIPE,
                                stderr=subprocess.DEVNULL, cwd=self._cwd.name)
        assert proc.stdout is not None
        out_fd = proc.stdout.fileno()
        deadline = time.monotonic() + self._ready_timeout_s
        text, slave = b"", None
        while slave is None and time.monotonic() < deadline:
            ready, _, _ = select.select([out_fd], [], [], max(deadline - time.monotonic(), 0))
            if not ready:
                break
            chunk = os.read(out_fd, 4096)
            if not chunk:
                break  # the harness exited
            text += chunk
            for line in text.split(b"\n")[:-1]:
                if line.startswith(b"READY "):
                    slave = line.split(maxsplit=1)[1].strip().decode()
        if slave is None:
            proc.kill()
            proc.wait()
            proc.stdout.close()
            raise SimavrError(f"sim_pty did not report its pty within {self._ready_timeout_s} s: "
                              f"{text.decode(errors='replace')[-300:]!r}")
        fd = os.open(slave, os.O_RDWR | os.O_NOCTTY | os.O_NONBLOCK)
        tty.setraw(fd)
        with self._lock:
            self._proc = proc
            self._harness_fd = fd

    def _kill(self) -> None:
        with self._lock:
            proc, fd = self._proc, self._harness_fd
            self._proc, self._harness_fd = None, None
        if fd is not None:
            os.close(fd)
        if proc is not None:
            proc.terminate()
            try:
                proc.wait(timeout=5)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()
            if proc.stdout is not None:
                proc.stdout.close()
        if self._cwd is not None:
            self._cwd.cleanup()
            self._cwd = None

    @property
    def alive(self) -> bool:
        """True while the harness process runs."""
        with self._lock:
            proc = self._proc
        return proc is not None and proc.poll() is None

    def restart(self) -> None:
        """Reset the node: stop the harness and start a fresh one behind the same pty."""
        self._kill()
        self._launch()

    def _relay(self) -> None:
        master_fd = self._master.fileno()
        while not self._stop.is_set():
            with self._lock:
                harness_fd = self._harness_fd
            fds = [master_fd] + ([harness_fd] if harness_fd is not None else [])
            try:
                ready, _, _ = select.select(fds, [], [], 0.05)
            except (OSError, ValueError):
                continue  # a descriptor was closed by restart(): take the new one
            for fd in ready:
                try:
                    data = os.read(fd, 4096)
                except BlockingIOError:
                    continue
                except OSError:
                    data = b""
                if not data:
                    if fd != master_fd:
                        time.sleep(0.05)  # harness gone (being restarted): do not spin
                    continue
                out = harness_fd if fd == master_fd else master_fd
                self.traffic.append((time.monotonic(), "C2R" if fd == master_fd else "R2C", data))
                if out is None:
                    continue  # bytes from the host while the node is down are lost, as on a wire
                try:
                    os.write(out, data)
                except OSError:
                    pass

    def close(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2)
        self._kill()
        self._master.close()

    def __enter__(self) -> SimavrBridge:
        self.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
