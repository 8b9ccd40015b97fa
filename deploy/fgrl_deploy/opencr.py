"""The OpenCR board over DYNAMIXEL Protocol 2.0 (dynamixel-sdk), with every transaction guarded.

The SDK lets a vanished port escape as whatever the OS raised (termios.error, OSError,
serial.SerialException) and leaves its port marked busy afterwards; here each
transaction catches those, and the port is declared lost on the first OS error or after
LOST_AFTER failed transactions *in a row* (a late reply now and then is not a lost port:
any success resets the count). A lost board is closed, reported with the reason, and
reopened on a fresh PortHandler; the first write after every open is zero velocity.
"""

from __future__ import annotations

import termios
import time

import serial
from dynamixel_sdk import COMM_SUCCESS, PacketHandler, PortHandler

from fgrl_deploy import dxl

PORT_ERRORS = (OSError, termios.error, serial.SerialException)
ZERO_VELOCITY = dxl.velocity_command(0.0, 0.0)


class PortUnavailable(OSError):
    """A port that cannot be opened, or a board that does not answer on it; str() says why."""


class OpenCr:
    """One OpenCR on one serial port: guarded reads and writes, lost and reopened as a whole."""

    LOST_AFTER = 5  # failed transactions in a row

    def __init__(self, port_name: str, *, on_lost=None) -> None:
        self.port_name = port_name
        self.ok = False
        self.failures_in_a_row = 0
        self.last_error = ""
        self._on_lost = on_lost or (lambda reason: None)
        self._packets = PacketHandler(2.0)
        self._port: PortHandler | None = None
        self._opening = False  # a failure while opening is open()'s to report, not a lost board

    # -- opening ------------------------------------------------------------------------
    def open(self) -> None:
        """Opens the port, checks the board answers, zeroes the velocity, enables torque.

        Raises PortUnavailable with the OS's reason (no such device, permission denied, ...).
        """
        self.close()
        self._opening = True
        try:
            self._open()
        finally:
            self._opening = False

    def _open(self) -> None:
        self._port = PortHandler(self.port_name)  # fresh: the SDK's busy flag may be stuck on the old one
        try:
            if not self._port.openPort():
                raise PortUnavailable(f"{self.port_name}: the SDK refused to open it at {dxl.OPENCR_BAUD} baud")
        except PORT_ERRORS as exc:
            self._port = None
            raise PortUnavailable(f"{self.port_name}: {_reason(exc)}") from None
        self.ok, self.failures_in_a_row = True, 0
        if self.read(dxl.MODEL_NUMBER, 2) is None:
            reason = self.last_error or "no reply"
            self.close()
            raise PortUnavailable(f"{self.port_name}: no OpenCR answers (ID {dxl.OPENCR_ID}): {reason}")
        if not self.confirm_write(dxl.CMD_LINEAR_X, ZERO_VELOCITY) or not self.confirm_write(
            dxl.TORQUE_ENABLE, b"\x01"
        ):
            reason = self.last_error or "read back differs"
            self.close()
            raise PortUnavailable(f"{self.port_name}: the OpenCR did not take zero velocity and torque on: {reason}")

    def close(self) -> None:
        self.ok = False
        if self._port is not None:
            try:
                self._port.closePort()
            except PORT_ERRORS + (AttributeError,):  # a vanished port may fail to close: it is gone either way
                pass
        self._port = None

    # -- transactions -------------------------------------------------------------------
    def _transaction(self, what: str, call):
        """(result, value) of one SDK call; failures counted in a row, an OS error loses the port."""
        if not self.ok or self._port is None:
            return False, None
        try:
            value, result, error = call(self._port)
        except PORT_ERRORS as exc:
            self._lost(f"{what}: {_reason(exc)}")
            return False, None
        if result != COMM_SUCCESS or error:
            self.failures_in_a_row += 1
            self.last_error = f"{what}: {self._packets.getTxRxResult(result) if result else f'error {error}'}"
            if self.failures_in_a_row >= self.LOST_AFTER:
                self._lost(f"{self.LOST_AFTER} transactions in a row failed (last: {self.last_error})")
            return False, None
        self.failures_in_a_row = 0
        return True, value

    def _lost(self, reason: str) -> None:
        self.last_error = reason
        was_open = self.ok
        self.close()
        if was_open and not self._opening:
            self._on_lost(reason)

    def read(self, address: int, length: int) -> bytes | None:
        ok, data = self._transaction(
            f"read {address}+{length}", lambda port: self._packets.readTxRx(port, dxl.OPENCR_ID, address, length)
        )
        if not ok or data is None or len(data) != length:
            return None
        return bytes(data)

    def write(self, address: int, data: bytes) -> bool:
        def call(port):
            result, error = self._packets.writeTxRx(port, dxl.OPENCR_ID, address, len(data), list(data))
            return None, result, error

        return self._transaction(f"write {address}+{len(data)}", call)[0]

    def confirm_write(self, address: int, data: bytes) -> bool:
        """Writes, then reads the registers back: True only when they hold what was written."""
        return self.write(address, data) and self.read(address, len(data)) == data

    # -- what the bridge asks for -------------------------------------------------------
    def stop(self, *, torque_off: bool = False) -> bool:
        """Zero velocity (and torque off), confirmed by reading the registers back."""
        if not self.confirm_write(dxl.CMD_LINEAR_X, ZERO_VELOCITY):
            return False
        return not torque_off or self.confirm_write(dxl.TORQUE_ENABLE, b"\x00")


def _reason(exc: BaseException) -> str:
    """The OS's words for a port error (pyserial wraps errno in its own message)."""
    if isinstance(exc, termios.error) and len(exc.args) == 2:
        return f"[Errno {exc.args[0]}] {exc.args[1]}"
    return str(exc) or type(exc).__name__


def open_with_retries(board: OpenCr, deadline_s: float, every_s: float = 0.2) -> bool:
    """Tries to (re)open a board until deadline_s from now; True once it is open."""
    end = time.monotonic() + deadline_s
    while True:
        try:
            board.open()
            return True
        except PortUnavailable as exc:
            board.last_error = str(exc)
        if time.monotonic() + every_s > end:
            return False
        time.sleep(every_s)
