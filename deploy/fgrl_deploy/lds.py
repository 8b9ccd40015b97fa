"""LiDAR packet parsers for the TurtleBot3's LDS-01 (HLS-LFCD2) and LDS-02 (LD08).

Both turn a byte stream into full revolutions in the counter-clockwise order the rest of
the bridge expects (ranges[i] at angle i * increment from the robot's +x axis). Bytes
before a sync are skipped; malformed packets are counted, never raised, and never give
ranges: a revolution with a packet that failed its checksum (or a packet missing) is
dropped whole, so a damaged reading can neither show an obstacle that is not there nor
hide one that is.
"""

from __future__ import annotations

import math
import struct
from dataclasses import dataclass

LDS01_BAUD = 230400
LDS01_PACKET = 42
LDS01_PACKETS = 60
LDS02_BAUD = 115200
LDS02_PACKET = 47


@dataclass
class Counters:
    bytes: int = 0
    packets: int = 0  # whole packets that passed their checks
    bad_sync: int = 0
    bad_checksum: int = 0
    bad_packets: int = 0
    revolutions: int = 0


@dataclass
class Revolution:
    ranges: list[float]  # [m], ranges[i] at i * angle_increment counter-clockwise; 0: no return
    angle_increment: float  # [rad]
    rpm: float


def lds01_checksum_ok(packet: bytes) -> bool:
    """The third-party rule (ROBOTIS's driver checks nothing): byte40 = 0xFF - sum(0..39) % 256, byte41 = byte40."""
    expected = 0xFF - (sum(packet[:40]) % 256)
    return packet[40] == expected and packet[41] == expected


def lds01_packet(index: int, samples_mm: list[int], rpm: float = 300.0, intensity: int = 1000) -> bytes:
    """One 42-byte packet (for emulators): 6 raw samples of packet `index` (0..59), ranges in mm."""
    body = bytes([0xFA, 0xA0 + index]) + struct.pack("<H", round(rpm * 10))
    for mm in samples_mm:
        body += struct.pack("<HHH", intensity, mm, 0)
    check = 0xFF - (sum(body) % 256)
    return body + bytes([check, check])


class Lds01Parser:
    """Stream -> revolutions. Raw sample n = 6p + k runs clockwise; ranges[359 - n] is counter-clockwise.

    checksum: drop packets that fail the checksum rule above (the default). ROBOTIS's own
    driver checks nothing, so a firmware that fills bytes 40-41 otherwise would fail every
    packet; `lidar_diagnosis` then names the bridge's --lidar-checksum flag.
    """

    def __init__(self, *, checksum: bool = True) -> None:
        self.buffer = bytearray()
        self.counters = Counters()
        self.checksum = checksum
        self._raw = [0] * 360
        self._seen: set[int] = set()
        self._tainted = False  # this revolution lost a packet to its checksum: it is dropped
        self._rpm = 0.0

    def feed(self, data: bytes) -> list[Revolution]:
        self.buffer += data
        self.counters.bytes += len(data)
        out = []
        while len(self.buffer) >= LDS01_PACKET:
            if self.buffer[0] != 0xFA or not 0xA0 <= self.buffer[1] < 0xA0 + LDS01_PACKETS:
                self.counters.bad_sync += 1
                nxt = self.buffer.find(b"\xfa", 1)
                del self.buffer[: nxt if nxt > 0 else len(self.buffer)]
                continue
            packet = bytes(self.buffer[:LDS01_PACKET])
            del self.buffer[:LDS01_PACKET]
            if self.checksum and not lds01_checksum_ok(packet):
                self.counters.bad_checksum += 1
                self._tainted = True
                continue
            self.counters.packets += 1  # packets that passed
            p = packet[1] - 0xA0
            if p == 0 and (self._seen or self._tainted):  # the last turn ended without its packet 59
                self._finish()
            self._rpm = struct.unpack_from("<H", packet, 2)[0] / 10.0
            for k in range(6):
                _, mm, _ = struct.unpack_from("<HHH", packet, 4 + 6 * k)
                self._raw[6 * p + k] = mm
            self._seen.add(p)
            if p == LDS01_PACKETS - 1:  # the turn's last packet: it is whole or it is dropped
                rev = self._finish()
                if rev:
                    out.append(rev)
        return out

    def _finish(self) -> Revolution | None:
        complete = len(self._seen) == LDS01_PACKETS and not self._tainted
        self._seen, self._tainted = set(), False
        if not complete:
            self.counters.bad_packets += 1  # a revolution with packets missing or damaged: dropped
            return None
        self.counters.revolutions += 1
        ranges = [self._raw[359 - i] / 1000.0 for i in range(360)]
        return Revolution(ranges, math.radians(1.0), self._rpm)


def _crc8_table() -> list[int]:
    table = []
    for i in range(256):
        c = i
        for _ in range(8):
            c = ((c << 1) ^ 0x4D) & 0xFF if c & 0x80 else (c << 1) & 0xFF
        table.append(c)
    return table


_CRC8 = _crc8_table()


def crc8(data: bytes) -> int:
    c = 0
    for b in data:
        c = _CRC8[(c ^ b) & 0xFF]
    return c


def lds02_packet(
    start_deg: float, end_deg: float, distances_mm: list[int], speed_dps: int = 1800, stamp: int = 0
) -> bytes:
    """One 47-byte LD08 packet (for emulators): 12 points from start to end angle."""
    body = bytes([0x54, 0x2C]) + struct.pack("<HH", speed_dps, round(start_deg * 100) % 36000)
    for mm in distances_mm:
        body += struct.pack("<HB", mm, 200)
    body += struct.pack("<HH", round(end_deg * 100) % 36000, stamp)
    return body + bytes([crc8(body)])


class Lds02Parser:
    """Stream -> revolutions of 360 one-degree bins (nearest point wins), counter-clockwise."""

    def __init__(self) -> None:
        self.buffer = bytearray()
        self.counters = Counters()
        self._bins = [0.0] * 360
        self._last_start: float | None = None

    def feed(self, data: bytes) -> list[Revolution]:
        self.buffer += data
        self.counters.bytes += len(data)
        out = []
        while len(self.buffer) >= LDS02_PACKET:
            if self.buffer[0] != 0x54 or self.buffer[1] != 0x2C:
                self.counters.bad_sync += 1
                nxt = self.buffer.find(b"\x54", 1)
                del self.buffer[: nxt if nxt > 0 else len(self.buffer)]
                continue
            packet = bytes(self.buffer[:LDS02_PACKET])
            if crc8(packet[:46]) != packet[46]:
                self.counters.bad_checksum += 1
                del self.buffer[:1]  # maybe a false sync: look again one byte on
                continue
            del self.buffer[:LDS02_PACKET]
            self.counters.packets += 1
            speed, start = struct.unpack_from("<HH", packet, 2)
            end = struct.unpack_from("<H", packet, 42)[0]
            step = ((end - start + 36000) % 36000) / 11 / 100.0
            if self._last_start is not None and start / 100.0 < self._last_start:
                self.counters.revolutions += 1
                out.append(Revolution(list(self._bins), math.radians(1.0), speed / 6.0))
                self._bins = [0.0] * 360
            self._last_start = start / 100.0
            for k in range(12):
                mm = struct.unpack_from("<H", packet, 6 + 3 * k)[0]
                clockwise = start / 100.0 + k * step
                ccw = int(round((360.0 - clockwise) % 360.0)) % 360
                self._bins[ccw] = mm / 1000.0
        return out


def lidar_diagnosis(model: str, before: Counters, after: Counters) -> str | None:
    """Why bytes arrive but no revolution does, between two readings of a parser's counters.

    None while revolutions arrive or nothing arrives (a silent port is the bridge's no-scan
    rule). Otherwise a sentence that names the flag to change: the other model's packets look
    like noise at this model's baud rate, and an LDS-01 firmware with another checksum fails
    every packet.
    """
    arrived = after.bytes - before.bytes
    good = after.packets - before.packets
    if arrived < 2 * LDS02_PACKET or after.revolutions > before.revolutions:
        return None
    other = "lds02" if model == "lds01" else "lds01"
    name = {"lds01": "LDS-01", "lds02": "LDS-02"}
    checksums = after.bad_checksum - before.bad_checksum
    # An LDS-01 whose checksum is not this rule's: most bytes sit in packets that synced (noise at
    # the wrong baud rate syncs now and then, but not on most of its bytes).
    if model == "lds01" and checksums >= max(good, 1) and checksums * LDS01_PACKET >= arrived / 2:
        return (
            f"{checksums} LDS-01 packets failed their checksum and {good} passed: if this firmware fills "
            "bytes 40-41 another way, pass --lidar-checksum ignore"
        )
    if good == 0:
        return (
            f"{arrived} bytes but no {name[model]} packet ({after.bad_sync - before.bad_sync} bad syncs, "
            f"{checksums} bad checksums): is it an {name[other]}? pass --lidar {other}"
        )
    return None
