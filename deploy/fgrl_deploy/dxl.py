"""DYNAMIXEL Protocol 2.0 packets (for the OpenCR board), as pure functions.

instruction: FF FF FD 00 | ID | LEN_L LEN_H | INST | params | CRC_L CRC_H, LEN = len(params) + 3
status:      FF FF FD 00 | ID | LEN_L LEN_H | 0x55 | ERR | params | CRC_L CRC_H, LEN = len(params) + 4
After the instruction byte every FF FF FD is stuffed to FF FF FD FD (LEN counts it).
The bridge talks to the board through dynamixel-sdk; these functions are for the tests'
OpenCR emulator and for checking what goes over the wire.
"""

from __future__ import annotations

import struct

HEADER = b"\xff\xff\xfd\x00"
PING, READ, WRITE, SYNC_READ, SYNC_WRITE, STATUS = 0x01, 0x02, 0x03, 0x82, 0x83, 0x55
BROADCAST = 0xFE


class PacketError(ValueError):
    """A malformed packet: bad header, length or CRC."""


def _crc_table() -> list[int]:
    table = []
    for i in range(256):
        c = i << 8
        for _ in range(8):
            c = ((c << 1) ^ 0x8005) if c & 0x8000 else (c << 1)
        table.append(c & 0xFFFF)
    return table


_TABLE = _crc_table()


def crc16(data: bytes) -> int:
    """CRC-16/BUYPASS (polynomial 0x8005, init 0, not reflected)."""
    crc = 0
    for b in data:
        crc = ((crc << 8) ^ _TABLE[((crc >> 8) ^ b) & 0xFF]) & 0xFFFF
    return crc


def stuff(body: bytes) -> bytes:
    """Inserts FD after every FF FF FD."""
    return body.replace(b"\xff\xff\xfd", b"\xff\xff\xfd\xfd")


def unstuff(body: bytes) -> bytes:
    return body.replace(b"\xff\xff\xfd\xfd", b"\xff\xff\xfd")


def _packet(dxl_id: int, payload: bytes) -> bytes:
    """payload = instruction (and error) and parameters, unstuffed."""
    body = stuff(payload)
    head = HEADER + bytes([dxl_id]) + struct.pack("<H", len(body) + 2)
    crc = crc16(head + body)
    return head + body + struct.pack("<H", crc)


def instruction(dxl_id: int, inst: int, params: bytes = b"") -> bytes:
    return _packet(dxl_id, bytes([inst]) + params)


def status(dxl_id: int, error: int = 0, params: bytes = b"") -> bytes:
    return _packet(dxl_id, bytes([STATUS, error]) + params)


def read_instruction(dxl_id: int, address: int, length: int) -> bytes:
    return instruction(dxl_id, READ, struct.pack("<HH", address, length))


def write_instruction(dxl_id: int, address: int, data: bytes) -> bytes:
    return instruction(dxl_id, WRITE, struct.pack("<H", address) + data)


def parse(packet: bytes) -> tuple[int, int, bytes]:
    """(id, instruction, parameters unstuffed) of one whole packet; PacketError if it is not one."""
    if len(packet) < 10 or packet[:4] != HEADER:
        raise PacketError("no Protocol 2.0 header")
    length = struct.unpack_from("<H", packet, 5)[0]
    if len(packet) != 7 + length:
        raise PacketError(f"length field {length} does not match {len(packet) - 7} bytes")
    (crc,) = struct.unpack_from("<H", packet, len(packet) - 2)
    if crc16(packet[:-2]) != crc:
        raise PacketError("CRC mismatch")
    body = unstuff(packet[7:-2])
    return packet[4], body[0], body[1:]


def split(buffer: bytearray) -> list[bytes]:
    """Takes every whole packet off the front of a byte stream; drops bytes before a header."""
    out = []
    while True:
        start = buffer.find(HEADER)
        if start < 0:
            del buffer[: max(0, len(buffer) - 3)]  # keep a possible partial header
            return out
        del buffer[:start]
        if len(buffer) < 7:
            return out
        length = struct.unpack_from("<H", buffer, 5)[0]
        if len(buffer) < 7 + length:
            return out
        out.append(bytes(buffer[: 7 + length]))
        del buffer[: 7 + length]


# The OpenCR's control table (turtlebot3_ros2 firmware), the part the bridge uses.
OPENCR_ID = 200
OPENCR_BAUD = 1_000_000
MODEL_NUMBER = 0  # 2 bytes
MILLIS = 10  # uint32
DEVICE_STATUS = 18  # int8, -1: motors not connected
HEARTBEAT = 19  # uint8
BATTERY_VOLTAGE = 42  # x 100
IMU_CALIBRATION = 59
ANGULAR_VELOCITY_Z = 68  # float32 rad/s
ORIENTATION_W = 96  # float32 quaternion w, x, y, z at 96, 100, 104, 108
PRESENT_VELOCITY_L = 128  # int32, 0.229 rpm
PRESENT_POSITION_L = 136  # int32 ticks (R at 140), 4096 per revolution
TORQUE_ENABLE = 149
CMD_LINEAR_X = 150  # int32, value x 100 (cm/s); six int32 from 150 to 173
CMD_ANGULAR_Z = 170
STATUS_BLOCK = (10, 172)  # what turtlebot3_node reads every 50 ms: addresses 10..181
TICKS_PER_REVOLUTION = 4096


def velocity_command(v: float, w: float) -> bytes:
    """The 24 bytes written at CMD_LINEAR_X: linear x, y, z, angular x, y, z, each int32 x 100."""
    return struct.pack("<6i", round(v * 100), 0, 0, 0, 0, round(w * 100))


def decode_status_block(data: bytes) -> dict:
    """The values of a STATUS_BLOCK read (addresses 10..181)."""
    base = STATUS_BLOCK[0]
    if len(data) != STATUS_BLOCK[1]:
        raise PacketError(f"status block of {len(data)} bytes, expected {STATUS_BLOCK[1]}")

    def at(address: int, fmt: str):
        return struct.unpack_from(fmt, data, address - base)[0]

    return {
        "millis": at(MILLIS, "<I"),
        "device_status": at(DEVICE_STATUS, "<b"),
        "battery_voltage": at(BATTERY_VOLTAGE, "<i") / 100.0,
        "gyro_z": at(ANGULAR_VELOCITY_Z, "<f"),
        "orientation": tuple(at(ORIENTATION_W + 4 * i, "<f") for i in range(4)),  # w, x, y, z
        "ticks": (at(PRESENT_POSITION_L, "<i"), at(PRESENT_POSITION_L + 4, "<i")),
        "torque": at(TORQUE_ENABLE, "<B"),
    }
