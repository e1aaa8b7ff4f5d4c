"""The Robotiq driver against a real pymodbus TCP server with a Robotiq-like device model."""

from __future__ import annotations

import time

import pytest
from robotiq_device import RobotiqServer, SilentProxy

from lerobot_dough.robots.errors import GripperError, GripperFaultError, GripperTimeoutError
from lerobot_dough.robots.ur5_robotiq.robotiq_modbus import (
    GripperMode,
    Robotiq3FGripper,
    decode_status,
    encode_request,
    fault_message,
)


def test_request_encoding_matches_the_register_map() -> None:
    regs = encode_request(activate=True, mode=GripperMode.PINCH, go=True, position=200, speed=100, force=50)
    assert regs[0] >> 8 == 0x0B  # pinch + activate + go (notes: byte 0 = 0x0B)
    assert regs[1] == (0 << 8) | 200  # byte 2 reserved, byte 3 = finger A position
    assert regs[2] == (100 << 8) | 50  # speed A, force A
    with pytest.raises(ValueError, match="position"):
        encode_request(activate=True, position=256)


def test_status_decoding() -> None:
    # gACT=1, gMOD=1 (pinch), gGTO=1, gIMC=3, gSTA=3 -> 0b11_11_1_01_1 = 0xFB; fault 0x0D; gPRA 10, gPOA 12
    status = decode_status([0xFB00 | 0b00111111, 0x0D0A, 0x0C00, 0, 0, 0, 0, 0])
    assert status.activated and status.mode == GripperMode.PINCH and status.go
    assert status.init_status == 3 and status.motion_status == 3 and status.ready
    assert status.object_status == (3, 3, 3, 0)
    assert status.fault == 0x0D and status.position_request == 10 and status.position == 12
    assert "major" in fault_message(0x0D) and "activation" in fault_message(0x0D)


@pytest.mark.parametrize(("unit_id", "write", "read"), [(0, 0x03E8, 0x07D0), (9, 0, 0)])
def test_activate_and_move_on_both_register_layouts(unit_id: int, write: int, read: int) -> None:
    server = RobotiqServer(unit_id=unit_id, write_address=write, read_address=read).start()
    try:
        g = Robotiq3FGripper(
            "127.0.0.1", server.port, unit_id=unit_id, write_address=write, read_address=read, timeout_s=0.5
        )
        g.connect()
        assert not g.read_status().activated
        status = g.activate(GripperMode.PINCH, timeout_s=5)
        assert status.ready and status.mode == GripperMode.PINCH
        status = g.move(180, speed=255, force=10, timeout_s=5)
        assert status.position == 180 and status.motion_status == 3 and not status.contact
        status = g.move(20, speed=255, timeout_s=5)
        assert status.position == 20
        g.disconnect()
    finally:
        server.stop()


def test_object_contact_stops_fingers_early(robotiq_server: RobotiqServer) -> None:
    g = Robotiq3FGripper("127.0.0.1", robotiq_server.port, timeout_s=0.5)
    g.connect()
    g.activate()
    robotiq_server.model.object_at = 120
    status = g.move(255, speed=255, timeout_s=5)
    assert status.contact and status.position == 120 and status.object_status[0] == 2


def test_major_fault_raises_with_code(robotiq_server: RobotiqServer) -> None:
    g = Robotiq3FGripper("127.0.0.1", robotiq_server.port, timeout_s=0.5)
    g.connect()
    g.activate()
    robotiq_server.model.fault = 0x0F
    with pytest.raises(GripperFaultError, match=r"0x0F.*reset") as info:
        g.move(100)
    assert info.value.code == 0x0F
    # Re-activation clears the latched "automatic release completed" fault.
    assert g.activate().ready


def test_move_before_activation_is_refused(robotiq_server: RobotiqServer) -> None:
    g = Robotiq3FGripper("127.0.0.1", robotiq_server.port, timeout_s=0.5)
    g.connect()
    with pytest.raises(GripperError, match="not activated"):
        g.move(100)


def test_server_that_stops_answering_times_out_clearly(robotiq_server: RobotiqServer) -> None:
    proxy = SilentProxy(robotiq_server.port).start()
    try:
        g = Robotiq3FGripper("127.0.0.1", proxy.port, timeout_s=0.4)
        g.connect()
        assert g.activate().ready
        proxy.silence()
        t0 = time.monotonic()
        with pytest.raises(GripperTimeoutError, match="did not answer"):
            g.move(100)
        assert time.monotonic() - t0 < 3.0  # bounded by the timeout, no hang
    finally:
        proxy.stop()


def test_wrong_address_and_unit_id_name_the_problem(robotiq_server: RobotiqServer) -> None:
    g = Robotiq3FGripper("127.0.0.1", robotiq_server.port, write_address=0, read_address=0, timeout_s=0.5)
    g.connect()
    with pytest.raises(GripperError, match="illegal address"):
        g.read_status()
    other = RobotiqServer(unit_id=9, write_address=0, read_address=0).start()
    try:
        g = Robotiq3FGripper(
            "127.0.0.1", other.port, unit_id=3, write_address=0, read_address=0, timeout_s=0.5
        )
        g.connect()
        with pytest.raises(GripperError, match="unit"):
            g.read_status()
    finally:
        other.stop()


def test_nothing_listening_is_a_clear_connect_error() -> None:
    from robotiq_device import free_port

    g = Robotiq3FGripper("127.0.0.1", free_port(), timeout_s=0.3)
    with pytest.raises(GripperError, match="cannot connect"):
        g.connect()
    with pytest.raises(GripperError, match="not connected"):
        g.read_status()
