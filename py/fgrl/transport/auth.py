"""Authenticated messages: an HMAC trailer on what can move a robot or change a model.

With a key file shared by the run's processes (FGRL_AUTH_KEY_FILE, or --auth-key on
fgrl-launch and fgrl-bridge), every message on a protected channel (a robot's CMD, the
simulator's RESET, the model exchange's LOCAL, GLOBAL and REQUEST) leaves with a trailer:

    b"FGA1" | session (8 bytes) | time (8 bytes, microseconds since the epoch, big-endian)
            | HMAC-SHA256(key, b"FGA1" | channel | message | session | time)[:16]

A receiver with the key drops a message on a protected channel that has no trailer, whose
MAC does not verify, whose time is more than the window (5 s) away from its own clock, or
that is not newer than the last one it accepted from the same session: forged, altered,
stale and replayed messages. The trailer follows the LCM encoding, so decoders that do not
know it (lcm-spy, fgrl-log, fgrl-sim, which moves no real robot) read the message as usual.
Hosts of one run need clocks within the window of each other (NTP does far better).

Why by hand: LCM has no authentication of its own, and a trailer keeps the message types,
their fingerprints and every existing tool unchanged; the cryptography is Python's hmac.
"""

from __future__ import annotations

import hashlib
import hmac
import os
import re
import struct
import time
from pathlib import Path

from fgrl.transport.lcm_wrapper import WrappedLCM

MAGIC = b"FGA1"
TRAILER_BYTES = 4 + 8 + 8 + 16
KEY_VARIABLE = "FGRL_AUTH_KEY_FILE"
WINDOW_S = 5.0
PROTECTED = re.compile(r".*/(CMD|SIM/RESET|FL/LOCAL|FL/GLOBAL|FL/REQUEST)$")


class AuthError(ValueError):
    """A key file that cannot be used."""


def load_key(path: str | Path) -> bytes:
    """The key in a file: at least 16 bytes (say `head -c 32 /dev/urandom > run.key`)."""
    path = Path(path)
    try:
        key = path.read_bytes()
    except OSError as exc:
        raise AuthError(f"cannot read the key file {path}: {exc.strerror or exc}") from None
    if len(key.strip()) < 16:
        raise AuthError(f"the key file {path} holds {len(key.strip())} bytes; a key needs at least 16")
    return key.strip()


def key_from_environment() -> bytes | None:
    path = os.environ.get(KEY_VARIABLE)
    return load_key(path) if path else None


def protected(channel: str) -> bool:
    return PROTECTED.match(channel) is not None


def _mac(key: bytes, channel: str, message: bytes, session: bytes, utime: bytes) -> bytes:
    return hmac.new(key, MAGIC + channel.encode() + message + session + utime, hashlib.sha256).digest()[:16]


class Signer:
    """Adds the trailer; one session per process, times strictly increasing."""

    def __init__(self, key: bytes) -> None:
        self.key, self.session, self._last = key, os.urandom(8), 0

    def sign(self, channel: str, message: bytes) -> bytes:
        now = max(int(time.time() * 1e6), self._last + 1)
        self._last = now
        utime = struct.pack(">q", now)
        return message + MAGIC + self.session + utime + _mac(self.key, channel, message, self.session, utime)


class Verifier:
    """Checks and strips the trailer; counts what it dropped and why."""

    def __init__(self, key: bytes, *, window_s: float = WINDOW_S) -> None:
        self.key, self.window_s = key, window_s
        self._newest: dict[tuple[bytes, str], int] = {}  # (session, channel) -> newest time accepted
        self.dropped = {"unauthenticated": 0, "bad mac": 0, "stale": 0, "replayed": 0}

    def verify(self, channel: str, data: bytes) -> bytes | None:
        """The message without its trailer, or None (and a count) when it must be dropped."""
        if len(data) < TRAILER_BYTES or data[-TRAILER_BYTES:][:4] != MAGIC:
            self.dropped["unauthenticated"] += 1
            return None
        message, trailer = data[:-TRAILER_BYTES], data[-TRAILER_BYTES:]
        session, utime, mac = trailer[4:12], trailer[12:20], trailer[20:]
        if not hmac.compare_digest(mac, _mac(self.key, channel, message, session, utime)):
            self.dropped["bad mac"] += 1
            return None
        sent = struct.unpack(">q", utime)[0]
        if abs(time.time() * 1e6 - sent) > self.window_s * 1e6:
            self.dropped["stale"] += 1
            return None
        if sent <= self._newest.get((session, channel), -1):
            self.dropped["replayed"] += 1
            return None
        if len(self._newest) > 4096:  # entries older than the window cannot pass anyway
            horizon = time.time() * 1e6 - self.window_s * 1e6
            self._newest = {s: t for s, t in self._newest.items() if t >= horizon}
        self._newest[(session, channel)] = sent
        return message


class AuthLCM(WrappedLCM):
    """An lcm.LCM (or FaultyLCM) that signs what it publishes on protected channels and
    verifies what it receives on them; other channels pass untouched."""

    def __init__(self, inner, key: bytes) -> None:
        super().__init__(inner)
        self.signer, self.verifier = Signer(key), Verifier(key)

    def publish(self, channel: str, data: bytes) -> None:
        self.inner.publish(channel, self.signer.sign(channel, bytes(data)) if protected(channel) else data)

    def subscribe(self, channel: str, handler):
        def checked(ch: str, data: bytes) -> None:
            if protected(ch):
                data = self.verifier.verify(ch, data)
                if data is None:
                    return
            handler(ch, data)

        return self.inner.subscribe(channel, checked)


def host_local(url: str | None) -> bool:
    """Whether an LCM URL keeps its traffic on this host: LCM's default, or udpm or mpudpm with ttl=0."""
    if not url:
        url = os.environ.get("LCM_DEFAULT_URL", "")
        if not url:
            return True  # LCM's own default is udpm://239.255.76.67:7667?ttl=0
    if url.startswith("memq://"):
        return True
    if not url.startswith(("udpm://", "mpudpm://")):
        return False
    match = re.search(r"[?&]ttl=(\d+)", url)
    return match is None or int(match.group(1)) == 0
