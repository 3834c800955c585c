"""The Python servo model (daq.sim.servo) and the C logic produce identical pulse sequences."""

from __future__ import annotations

import ctypes
import importlib.util
from pathlib import Path

from hypothesis import given, settings
from hypothesis import strategies as st

from daq.sim.servo import ServoConfig, ServoLogic

_spec = importlib.util.spec_from_file_location("fw_logic", Path(__file__).with_name("test_logic.py"))
assert _spec and _spec.loader
fw_logic = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(fw_logic)

pulses = st.one_of(st.floats(allow_nan=True, allow_infinity=True, width=32),
                   st.floats(400, 2600, width=32), st.integers(500, 2500).map(float))
ops = st.lists(st.one_of(st.tuples(st.just("cmd"), pulses),
                         st.tuples(st.just("frames"), st.integers(1, 200)),
                         st.tuples(st.just("seen"), st.none())), max_size=40)


def _run(ops_list: list, c: fw_logic.Servo, py: ServoLogic) -> None:
    for op, arg in ops_list:
        if op == "cmd":
            assert c.command(arg) == py.command(arg), arg
        elif op == "seen":
            c.lib.servo_host_seen(c.state)
            py.host_seen()
        else:
            assert c.frames(arg) == [py.frame() for _ in range(arg)]
        assert (c.current_us, c.target_us, c.failsafe, c.enabled, c.frames_since_host) == (
            py.current_us, py.target_us, py.failsafe, py.enabled, py.frames_since_host)


def test_defaults_agree(logic_lib: ctypes.CDLL) -> None:
    cfg = fw_logic.Servo(logic_lib).cfg
    py = ServoConfig()
    assert (cfg.min_us, cfg.max_us, cfg.accept_min_us, cfg.accept_max_us, cfg.slew_us_per_frame,
            cfg.timeout_frames) == (py.min_us, py.max_us, py.accept_min_us, py.accept_max_us,
                                    py.slew_us_per_frame, py.timeout_frames)


@settings(max_examples=150, deadline=None)
@given(ops=ops, slew=st.sampled_from([0, 1, 20, 37]))
def test_identical_sequences(logic_lib: ctypes.CDLL, ops: list, slew: int) -> None:
    c = fw_logic.Servo(logic_lib, slew_us_per_frame=slew)
    py = ServoLogic(ServoConfig(slew_us_per_frame=slew))
    _run(ops, c, py)


def test_long_silence_saturates_identically(logic_lib: ctypes.CDLL) -> None:
    c = fw_logic.Servo(logic_lib)
    py = ServoLogic()
    _run([("cmd", 1234.5), ("frames", 70_000), ("cmd", 2000.0), ("frames", 60)], c, py)


def test_node_model_sends_byte_identical_frames(node_lib: ctypes.CDLL) -> None:
    import os

    os.environ.setdefault("MAVLINK20", "1")
    from pymavlink.dialects.v20 import common

    from daq.sim.servo import ServoNodeModel

    spec = importlib.util.spec_from_file_location("fw_node", Path(__file__).with_name("test_node.py"))
    assert spec and spec.loader
    fw_node = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(fw_node)
    c_node = fw_node.Node(node_lib, reset_cause=0x01)
    model = ServoNodeModel(reset_cause=0x01)
    mav = common.MAVLink(None, srcSystem=255, srcComponent=190)
    script: list[tuple[str, object]] = [("frames", 60)]
    for us, frames in [(1500, 20), (1800, 30), (3000, 5), (1000.4, 80), (float("nan"), 10)]:
        script += [("cmd", mav.command_long_encode(1, 140, 183, 0, 1, us, 0, 0, 0, 0, 0).pack(mav)),
                   ("frames", frames)]
    script += [("frames", 200), ("cmd", mav.heartbeat_encode(6, 8, 0, 0, 4).pack(mav)),
               ("frames", 60)]
    c_out, py_out = bytearray(), bytearray()
    for op, arg in script:
        if op == "cmd":
            c_node.feed(arg)
            py_out += b"".join(model.on_bytes(arg, now_s=-1.0))  # type: ignore[arg-type]
        else:
            for _ in range(arg):  # type: ignore[call-overload]
                c_node.frame()
                py_out += b"".join(model.frame())
        c_out += c_node.out
        c_node.out.clear()
        assert bytes(c_out) == bytes(py_out)
    assert len(c_out) > 1000
