"""A small Robotiq 3-Finger gripper driver over Modbus TCP (pymodbus), used in pinch mode (thesis 4.1.1).

Register map (Robotiq 3-Finger manual; bytes packed big-endian into 16-bit registers, reg_i = b[2i] << 8 | b[2i+1]):

Request (robot -> gripper, written with FC16 at ``write_address``), 16 bytes = 8 registers:
  byte 0: rACT (bit 0, activate), rMOD (bits 1-2: 0 basic, 1 pinch, 2 wide, 3 scissor), rGTO (bit 3, go to the
  requested position), rATR (bit 4, automatic release); byte 1: options (bit 2 rICF individual finger control,
  bit 3 rICS individual scissor control); byte 2 reserved; bytes 3/4/5: finger A position/speed/force
  (0 = open .. 255 = closed); 6-8 finger B; 9-11 finger C; 12-14 scissor; byte 15 padding.
Status (gripper -> robot, read at ``read_address``), 16 bytes = 8 registers:
  byte 0: gACT (bit 0), gMOD (bits 1-2), gGTO (bit 3), gIMC (bits 4-5: 0 reset, 1 activating, 2 mode change,
  3 done), gSTA (bits 6-7: 0 moving, 1 one or two fingers stopped early, 2 all stopped early, 3 all reached);
  byte 1: gDTA/gDTB/gDTC/gDTS object detection (2 bits each); byte 2: gFLT fault code (low nibble);
  bytes 3/4/5: finger A position request echo / position / current; 6-8 B; 9-11 C; 12-14 scissor.

Manual editions and integrations differ in where the registers live: 0x03E8 (write) / 0x07D0 (read) with any
unit id in the older manual, address 0 with unit id 9 in others, so both are configuration. Every call has a
timeout (socket timeout, no silent retries) and errors name the problem.
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass
from enum import IntEnum

from pymodbus.client import ModbusTcpClient
from pymodbus.exceptions import ConnectionException, ModbusException, ModbusIOException

from lerobot_dough.robots.errors import GripperError, GripperFaultError, GripperTimeoutError

logger = logging.getLogger(__name__)

#: Register base addresses of the older manual edition.
WRITE_ADDRESS_LEGACY: int = 0x03E8
READ_ADDRESS_LEGACY: int = 0x07D0
NUM_REGISTERS: int = 8


class GripperMode(IntEnum):
    BASIC = 0
    PINCH = 1
    WIDE = 2
    SCISSOR = 3


#: gFLT codes and their meaning (priority faults 0x05-0x07, minor 0x09-0x0B, major 0x0D-0x0F).
FAULT_MESSAGES: dict[int, str] = {
    0x05: "action delayed: activation (reactivation) must complete first",
    0x06: "action delayed: mode change must complete first",
    0x07: "the activation bit must be set before an action",
    0x09: "the communication chip is not ready (may be booting)",
    0x0A: "changing mode fault: interference detected on the scissor axis (< 20 s)",
    0x0B: "automatic release in progress",
    0x0D: "activation fault: check for interference or another error",
    0x0E: "changing mode fault: interference detected on the scissor axis (> 20 s)",
    0x0F: "automatic release completed; a reset (rACT = 0, then activation) is required",
}
PRIORITY_FAULTS = frozenset({0x05, 0x06, 0x07})
MAJOR_FAULTS = frozenset({0x0D, 0x0E, 0x0F})


def fault_message(code: int) -> str:
    severity = "major" if code in MAJOR_FAULTS else "priority" if code in PRIORITY_FAULTS else "minor"
    return f"gripper fault 0x{code:02X} ({severity}): {FAULT_MESSAGES.get(code, 'unknown fault code')}"


def _bytes_to_registers(data: list[int]) -> list[int]:
    if len(data) % 2:
        data = [*data, 0]
    return [(data[i] << 8) | data[i + 1] for i in range(0, len(data), 2)]


def _registers_to_bytes(regs: list[int]) -> list[int]:
    out: list[int] = []
    for r in regs:
        out += [(r >> 8) & 0xFF, r & 0xFF]
    return out


def _byte(name: str, value: int) -> int:
    v = int(value)
    if not 0 <= v <= 255:
        raise ValueError(f"gripper {name} must be in 0..255, got {value}")
    return v


def encode_request(
    *,
    activate: bool,
    mode: GripperMode = GripperMode.PINCH,
    go: bool = False,
    auto_release: bool = False,
    position: int = 0,
    speed: int = 255,
    force: int = 0,
) -> list[int]:
    """The 8 request registers. Without rICF all fingers follow finger A's values; B and C get the same."""
    b0 = int(activate) | (int(mode) & 0b11) << 1 | int(go) << 3 | int(auto_release) << 4
    finger = [_byte("position", position), _byte("speed", speed), _byte("force", force)]
    return _bytes_to_registers([b0, 0, 0, *finger, *finger, *finger, *finger, 0])


@dataclass(frozen=True)
class GripperStatus:
    """Decoded status registers."""

    activated: bool  # gACT
    mode: GripperMode  # gMOD
    go: bool  # gGTO
    init_status: int  # gIMC: 0 reset, 1 activating, 2 mode change, 3 activation and mode change complete
    motion_status: int  # gSTA: 0 moving, 1/2 stopped early (contact), 3 all fingers at the requested position
    object_status: tuple[int, int, int, int]  # gDTA, gDTB, gDTC, gDTS
    fault: int  # gFLT
    position_request: int  # gPRA echo
    position: int  # gPOA, finger A position 0 (open) .. 255 (closed)
    current: int  # gCUA

    @property
    def ready(self) -> bool:
        return self.activated and self.init_status == 3

    @property
    def moving(self) -> bool:
        return self.go and self.motion_status == 0

    @property
    def contact(self) -> bool:
        """A finger stopped on an object before reaching the requested position."""
        return self.motion_status in (1, 2)


def decode_status(registers: list[int]) -> GripperStatus:
    if len(registers) < NUM_REGISTERS:
        raise GripperError(f"expected {NUM_REGISTERS} status registers, got {len(registers)}")
    b = _registers_to_bytes(list(registers[:NUM_REGISTERS]))
    return GripperStatus(
        activated=bool(b[0] & 1),
        mode=GripperMode((b[0] >> 1) & 0b11),
        go=bool(b[0] >> 3 & 1),
        init_status=(b[0] >> 4) & 0b11,
        motion_status=(b[0] >> 6) & 0b11,
        object_status=(b[1] & 3, (b[1] >> 2) & 3, (b[1] >> 4) & 3, (b[1] >> 6) & 3),
        fault=b[2] & 0x0F,
        position_request=b[3],
        position=b[4],
        current=b[5],
    )


class Robotiq3FGripper:
    """Robotiq 3-Finger over Modbus TCP: activation, mode, position/speed/force, status and faults."""

    def __init__(
        self,
        host: str,
        port: int = 502,
        unit_id: int = 0,
        write_address: int = WRITE_ADDRESS_LEGACY,
        read_address: int = READ_ADDRESS_LEGACY,
        timeout_s: float = 1.0,
        status_function: str = "input",
        poll_interval_s: float = 0.02,
    ) -> None:
        if status_function not in ("input", "holding"):
            raise ValueError(
                f"status_function must be 'input' (FC04) or 'holding' (FC03), got {status_function!r}"
            )
        if timeout_s <= 0:
            raise ValueError(f"timeout_s must be positive, got {timeout_s}")
        self.host, self.port, self.unit_id = host, int(port), int(unit_id)
        self.write_address, self.read_address = int(write_address), int(read_address)
        self.timeout_s = float(timeout_s)
        self.status_function = status_function
        self.poll_interval_s = poll_interval_s
        self._client: ModbusTcpClient | None = None
        self._mode = GripperMode.PINCH
        self._last_request: list[int] | None = None

    # --- connection -------------------------------------------------------------------------------------------
    @property
    def is_connected(self) -> bool:
        return self._client is not None and self._client.connected

    def connect(self) -> None:
        client = ModbusTcpClient(
            self.host, port=self.port, timeout=self.timeout_s, retries=0, reconnect_delay=0
        )
        if not client.connect():
            client.close()
            raise GripperError(
                f"cannot connect to the Robotiq gripper at {self.host}:{self.port} (Modbus TCP)"
            )
        self._client = client
        logger.info("gripper connected at %s:%d (unit %d)", self.host, self.port, self.unit_id)

    def disconnect(self) -> None:
        if self._client is not None:
            self._client.close()
            self._client = None

    def _require_client(self) -> ModbusTcpClient:
        if self._client is None:
            raise GripperError("the gripper is not connected; call connect() first")
        return self._client

    def _call(self, what: str, fn, *args, **kwargs):
        """One Modbus request with the socket timeout; maps every failure to a GripperError that names it."""
        client = self._require_client()
        try:
            response = fn(*args, **kwargs)
        except ModbusIOException as exc:
            raise GripperTimeoutError(
                f"gripper at {self.host}:{self.port} did not answer '{what}' within {self.timeout_s} s: {exc}"
            ) from exc
        except ConnectionException as exc:
            client.close()
            raise GripperError(f"lost the Modbus connection to the gripper during '{what}': {exc}") from exc
        except ModbusException as exc:
            raise GripperError(f"Modbus error during '{what}': {exc}") from exc
        if response.isError():
            code = getattr(response, "exception_code", None)
            hint = ""
            if code == 2:
                hint = (
                    f" (illegal address: check the register bases write=0x{self.write_address:04X}, "
                    f"read=0x{self.read_address:04X}; editions use 0x03E8/0x07D0 or 0 with unit 9)"
                )
            elif code in (4, 10, 11):
                hint = f" (no device answers as unit id {self.unit_id}: check gripper_unit_id)"
            raise GripperError(f"gripper rejected '{what}' (unit {self.unit_id}): {response}{hint}")
        return response

    # --- raw access -------------------------------------------------------------------------------------------
    def write_request(self, registers: list[int]) -> None:
        client = self._require_client()
        self._call(
            "write request", client.write_registers, self.write_address, registers, device_id=self.unit_id
        )
        self._last_request = list(registers)

    def read_status(self) -> GripperStatus:
        client = self._require_client()
        fn = client.read_input_registers if self.status_function == "input" else client.read_holding_registers
        response = self._call(
            "read status", fn, self.read_address, count=NUM_REGISTERS, device_id=self.unit_id
        )
        return decode_status(list(response.registers))

    @staticmethod
    def check_fault(status: GripperStatus, allow_priority: bool = False) -> None:
        if status.fault and not (allow_priority and status.fault in PRIORITY_FAULTS):
            raise GripperFaultError(status.fault, fault_message(status.fault))

    # --- commands ---------------------------------------------------------------------------------------------
    def activate(self, mode: GripperMode = GripperMode.PINCH, timeout_s: float = 15.0) -> GripperStatus:
        """Reset, then activate in ``mode`` and wait until activation and mode change are complete (gIMC = 3)."""
        status = self.read_status()
        if status.activated and status.mode == mode and status.init_status == 3 and not status.fault:
            self._mode = mode
            return status
        self.write_request(encode_request(activate=False, mode=mode))  # clears latched faults (e.g. 0x0F)
        self.write_request(encode_request(activate=True, mode=mode, go=True, position=0, speed=255, force=0))
        self._mode = mode
        deadline = time.monotonic() + timeout_s
        while True:
            status = self.read_status()
            self.check_fault(status, allow_priority=True)
            if status.ready and status.mode == mode:
                logger.info("gripper activated in %s mode", mode.name.lower())
                return status
            if time.monotonic() > deadline:
                raise GripperTimeoutError(
                    f"gripper activation did not complete within {timeout_s} s (gIMC={status.init_status})"
                )
            time.sleep(self.poll_interval_s)

    def move(
        self, position: int, speed: int = 128, force: int = 64, wait: bool = True, timeout_s: float = 5.0
    ) -> GripperStatus:
        """Go to ``position`` (0 open .. 255 closed). With ``wait`` block until the fingers stop."""
        regs = encode_request(
            activate=True, mode=self._mode, go=True, position=position, speed=speed, force=force
        )
        status = self.read_status()
        if not status.ready:
            raise GripperError("the gripper is not activated; call activate() first")
        self.check_fault(status)
        self.write_request(regs)
        if not wait:
            return status
        return self.wait_until_stopped(position, timeout_s)

    def wait_until_stopped(self, position: int, timeout_s: float = 5.0) -> GripperStatus:
        deadline = time.monotonic() + timeout_s
        while True:
            status = self.read_status()
            self.check_fault(status)
            if status.position_request == position and status.motion_status != 0:
                return status
            if time.monotonic() > deadline:
                raise GripperTimeoutError(
                    f"gripper did not reach position {position} within {timeout_s} s "
                    f"(at {status.position}, gSTA={status.motion_status})"
                )
            time.sleep(self.poll_interval_s)

    def stop(self) -> None:
        """Stop finger motion now (clear rGTO, keep activation and mode)."""
        regs = (
            list(self._last_request) if self._last_request else encode_request(activate=True, mode=self._mode)
        )
        b = _registers_to_bytes(regs)
        b[0] &= ~(1 << 3)
        self.write_request(_bytes_to_registers(b))
