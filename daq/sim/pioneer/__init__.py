"""A simulated Pioneer 3-AT speaking P2OS/ARCOS: skid-steer model, odometry, gyro, watchdog.

``PioneerModel`` (`model`) is pure (no I/O): ``handle(cmd, now_s)`` applies one client command
and ``step(now_s)`` advances the physics, both returning the frames to send. True pose and the
controller's odometry are kept apart; systematic and random errors (``PioneerErrors``,
`errors`) act between them. ``PioneerSimServer`` (`link`) serves a model on TCP, a pty or an
in-process pipe, with injected link faults (``LinkFaults``).
"""

from daq.sim.pioneer.errors import PioneerErrors, PioneerErrorsError
from daq.sim.pioneer.link import LinkFaults, PioneerSimServer, PioneerWire
from daq.sim.pioneer.model import (
    GYRO_LSB_DEG_S,
    GYRO_SCALER_NOMINAL,
    NOMINAL_TRACK_MM,
    REV_COUNT_REF,
    PioneerModel,
)

__all__ = [
    "GYRO_LSB_DEG_S",
    "GYRO_SCALER_NOMINAL",
    "NOMINAL_TRACK_MM",
    "REV_COUNT_REF",
    "LinkFaults",
    "PioneerErrors",
    "PioneerErrorsError",
    "PioneerModel",
    "PioneerSimServer",
    "PioneerWire",
]
