"""A Robotiq-3-Finger-like Modbus TCP device for tests: a real pymodbus server on 127.0.0.1.

The device model echoes requests into the status registers, activates after a short delay, moves finger A
towards the requested position at a speed-dependent rate, stops early on an "object" and can be told to report a
fault code. ``SilentProxy`` forwards TCP traffic to it until it is told to stop answering.
"""

from __future__ import annotations

import asyncio
import socket
import threading
import time
from dataclasses import dataclass, field

from pymodbus.server import ModbusTcpServer
from pymodbus.simulator import DataType, SimData, SimDevice


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@dataclass
class RobotiqModel:
    activation_time_s: float = 0.15
    mode_change_time_s: float = 0.05
    #: Finger travel in position units per second at full speed (255).
    max_rate: float = 2000.0
    #: If set, closing stops at this position (an object between the fingers).
    object_at: int | None = None
    #: Fault code reported in gFLT (tests set it).
    fault: int = 0
    request: list[int] = field(default_factory=lambda: [0] * 16)
    position: float = 0.0
    activated_at: float | None = None
    mode_changed_at: float | None = None
    active_mode: int = 0
    last_update: float = field(default_factory=time.monotonic)
    writes: int = 0
    lock: threading.Lock = field(default_factory=threading.Lock)

    def on_write(self, data: list[int]) -> None:
        with self.lock:
            self._advance()
            now = time.monotonic()
            old_act = self.request[0] & 1
            self.request = data
            act, mode = data[0] & 1, (data[0] >> 1) & 3
            if not act:
                self.activated_at = None
                self.fault = 0 if self.fault == 0x0F else self.fault
            elif not old_act:
                self.activated_at = now
                self.active_mode = mode
            elif mode != self.active_mode:
                self.mode_changed_at = now
                self.active_mode = mode
            self.writes += 1

    def _advance(self) -> None:
        now = time.monotonic()
        dt, self.last_update = now - self.last_update, now
        if not self._ready(now) or not (self.request[0] >> 3) & 1:
            return
        target = float(self.request[3])
        if self.object_at is not None and target > self.object_at:
            target = float(self.object_at)
        step = self.max_rate * (self.request[4] + 1) / 256.0 * dt
        delta = target - self.position
        self.position = target if abs(delta) <= step else self.position + step * (1 if delta > 0 else -1)

    def _ready(self, now: float) -> bool:
        if self.activated_at is None or now - self.activated_at < self.activation_time_s:
            return False
        return self.mode_changed_at is None or now - self.mode_changed_at >= self.mode_change_time_s

    def status_bytes(self) -> list[int]:
        with self.lock:
            self._advance()
            now = time.monotonic()
            req = self.request
            act, go = req[0] & 1, (req[0] >> 3) & 1
            if self.activated_at is None:
                imc = 0
            elif now - self.activated_at < self.activation_time_s:
                imc = 1
            elif self.mode_changed_at is not None and now - self.mode_changed_at < self.mode_change_time_s:
                imc = 2
            else:
                imc = 3
            pos = round(self.position)
            fault = self.fault
            if go and not act:
                fault = fault or 0x07
            sta, dta = 0, 0
            if imc == 3 and go:
                if pos == req[3]:
                    sta, dta = 3, 3
                elif self.object_at is not None and req[3] > self.object_at and pos == self.object_at:
                    sta, dta = 2, 2
            b0 = act | self.active_mode << 1 | go << 3 | imc << 4 | sta << 6
            b1 = dta | dta << 2 | dta << 4
            finger = [req[3], pos, 10 if sta == 0 else 0]
            return [b0, b1, fault, *finger, *finger, *finger, *finger, 0]


def _to_regs(b: list[int]) -> list[int]:
    return [(b[i] << 8) | b[i + 1] for i in range(0, len(b), 2)]


def _to_bytes(regs: list[int]) -> list[int]:
    out: list[int] = []
    for r in regs:
        out += [(r >> 8) & 0xFF, r & 0xFF]
    return out


class RobotiqServer:
    """A pymodbus TCP server (own event loop in a thread) with a RobotiqModel behind its registers."""

    def __init__(self, unit_id: int = 0, write_address: int = 0x03E8, read_address: int = 0x07D0) -> None:
        self.model = RobotiqModel()
        self.port = free_port()
        self.unit_id, self.write_address, self.read_address = unit_id, write_address, read_address
        self._loop = asyncio.new_event_loop()
        self._server: ModbusTcpServer | None = None
        self._thread = threading.Thread(target=self._run, daemon=True)

    async def _action(self, func_code, start_address, address, count, registers, set_values):
        if func_code in (16, 6, 23) and set_values is not None and address == self.write_address:
            current = _to_bytes(registers[address - start_address : address - start_address + 8])
            new = _to_bytes(list(set_values))
            self.model.on_write(new + current[len(new) :])
        elif func_code in (3, 4) and address == self.read_address:
            registers[address - start_address : address - start_address + 8] = _to_regs(
                self.model.status_bytes()
            )
        return None

    async def _serve(self) -> None:
        device = SimDevice(
            id=self.unit_id,
            simdata=(
                [SimData(0, values=False, datatype=DataType.BITS)],
                [SimData(0, values=False, datatype=DataType.BITS)],
                [SimData(self.write_address, count=8, values=0, datatype=DataType.REGISTERS)],
                [SimData(self.read_address, count=8, values=0, datatype=DataType.REGISTERS)],
            ),
            action=self._action,
        )
        self._server = ModbusTcpServer(device, address=("127.0.0.1", self.port))
        await self._server.serve_forever()

    def _run(self) -> None:
        asyncio.set_event_loop(self._loop)
        self._loop.run_until_complete(self._serve())

    def start(self) -> RobotiqServer:
        self._thread.start()
        deadline = time.monotonic() + 5.0
        while time.monotonic() < deadline:
            try:
                socket.create_connection(("127.0.0.1", self.port), timeout=0.2).close()
                return self
            except OSError:
                time.sleep(0.02)
        raise RuntimeError("test Modbus server did not start")

    def stop(self) -> None:
        if self._server is not None:
            asyncio.run_coroutine_threadsafe(self._server.shutdown(), self._loop).result(timeout=5)
        self._thread.join(timeout=5)


class SilentProxy:
    """A TCP proxy to a server that, once ``silence()`` is called, keeps connections open but never answers."""

    def __init__(self, target_port: int) -> None:
        self.target_port = target_port
        self.port = free_port()
        self._silent = threading.Event()
        self._stop = threading.Event()
        self._listener = socket.create_server(("127.0.0.1", self.port))
        self._listener.settimeout(0.1)
        self._threads: list[threading.Thread] = []
        self._accept_thread = threading.Thread(target=self._accept, daemon=True)

    def start(self) -> SilentProxy:
        self._accept_thread.start()
        return self

    def silence(self) -> None:
        self._silent.set()

    def _accept(self) -> None:
        while not self._stop.is_set():
            try:
                client, _ = self._listener.accept()
            except TimeoutError:
                continue
            except OSError:
                return
            upstream = socket.create_connection(("127.0.0.1", self.target_port))
            for src, dst in ((client, upstream), (upstream, client)):
                t = threading.Thread(target=self._pipe, args=(src, dst), daemon=True)
                t.start()
                self._threads.append(t)

    def _pipe(self, src: socket.socket, dst: socket.socket) -> None:
        src.settimeout(0.1)
        while not self._stop.is_set():
            try:
                data = src.recv(4096)
            except TimeoutError:
                continue
            except OSError:
                return
            if not data:
                return
            if not self._silent.is_set():
                try:
                    dst.sendall(data)
                except OSError:
                    return

    def stop(self) -> None:
        self._stop.set()
        self._listener.close()
        for t in self._threads:
            t.join(timeout=1)
