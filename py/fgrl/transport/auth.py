"""Authenticated messages: an HMAC trailer on what can move a robot, change a model or stop a run.

With a key file shared by the run's processes (FGRL_AUTH_KEY_FILE, or --auth-key on
fgrl-launch, fgrl-sim and fgrl-bridge), every message on a protected channel (a robot's CMD,
the simulator's RESET and STATUS, the model exchange's LOCAL, GLOBAL and REQUEST) leaves with
a trailer:

    b"FGA1" | session (8 bytes) | time (8 bytes, microseconds since the epoch, big-endian)
            | HMAC-SHA256(key, b"FGA1" | channel | message | session | time)[:16]

A receiver with the key drops a message on a protected channel that has no trailer, whose
MAC does not verify, whose time is more than the window (5 s) away from its own clock, or
that is not newer than the last one it accepted from the same session: forged, altered,
stale and replayed messages; fgrl-sim does the same in C++ (cpp/sim/message_auth.cpp). The
trailer follows the LCM encoding, so decoders that do not know it (lcm-spy, fgrl-log) read
the message as usual. Hosts of one run need clocks within the window of each other (NTP does
far better). The key is the key file's bytes exactly as they are, at least 16 of them.

What a process refuses, and what it hears signed while it has no key, it says on stderr once
every REPORT_S per channel and cause, and counts (REFUSALS, for its summary).

Why by hand: LCM has no authentication of its own, and a trailer keeps the message types,
their fingerprints and every existing tool unchanged; the cryptography is Python's hmac.
"""

from __future__ import annotations

import hashlib
import hmac
import os
import re
import struct
import sys
import threading
import time
from pathlib import Path

from fgrl.transport.lcm_wrapper import WrappedLCM

MAGIC = b"FGA1"
TRAILER_BYTES = 4 + 8 + 8 + 16
KEY_VARIABLE = "FGRL_AUTH_KEY_FILE"
WINDOW_S = 5.0
PROTECTED = re.compile(r".*/(CMD|SIM/RESET|SIM/STATUS|FL/LOCAL|FL/GLOBAL|FL/REQUEST)$")
REPORT_S = 5.0
"""At most one line per channel and cause this often: a flood of refusals must not flood a log."""

MEANING = {
    "unauthenticated": "not signed: its sender has no key (--auth-key)",
    "bad mac": "its signature does not verify: its sender's key is not this host's, or the bytes were altered",
    "stale": "signed more than 5 s away from this host's clock: a replay, or clocks apart (NTP)",
    "replayed": "a replay of a message already accepted",
    "signed, no key here": "signed by the run's key, and this host has none (--auth-key): its own messages "
    "will be refused",
}
"""Each cause of a refusal in words (the simulator says the same, cpp/sim/lcm_node.cpp)."""


class AuthError(ValueError):
    """A key file that cannot be used."""


def load_key(path: str | Path) -> bytes:
    """The key in a file: its bytes exactly as they are, at least 16 (the docs make one with
    `head -c 32 /dev/urandom > run.key`; nothing is stripped, so every implementation of the
    trailer signs with the same bytes)."""
    path = Path(path)
    try:
        key = path.read_bytes()
    except OSError as exc:
        raise AuthError(f"cannot read the key file {path}: {exc.strerror or exc}") from None
    if len(key) < 16:
        raise AuthError(f"the key file {path} holds {len(key)} bytes; a key needs at least 16")
    return key


def resolved_key_file(path: str | Path) -> Path:
    """A key file's absolute path (children started elsewhere must find it), after load_key
    has checked it; AuthError with the reason otherwise."""
    load_key(path)
    return Path(path).resolve()


def lan_refusal(url: str | None, key: bytes | None, *, no_auth: bool) -> str:
    """Why a process must not start on url without a key, or "": a URL that leaves this host
    carries commands anyone on the network could send, unless told --no-auth."""
    if key is not None or no_auth or host_local(url):
        return ""
    return (
        f"{url!r} leaves this host, and anyone on the network could drive its robots or hand it a model: "
        "give the run's key (--auth-key FILE, or FGRL_AUTH_KEY_FILE), or --no-auth for an isolated network"
    )


class Refusals:
    """What this process refused on the bus, by channel and cause: counted, and said in words on
    stderr once every REPORT_S per channel and cause."""

    def __init__(self) -> None:
        self.counts: dict[tuple[str, str], int] = {}
        self._said: dict[tuple[str, str], tuple[float, int]] = {}  # -> (when, count then)
        self._lock = threading.Lock()

    def note(self, channel: str, why: str) -> None:
        with self._lock:
            n = self.counts[(channel, why)] = self.counts.get((channel, why), 0) + 1
            when, before = self._said.get((channel, why), (-REPORT_S, 0))
            now = time.monotonic()
            if now - when < REPORT_S:
                return
            self._said[(channel, why)] = (now, n)
        since = "start" if before == 0 else "the last report"
        print(
            f"{program()}: warning: refused {n - before} message(s) on {channel} since {since}: {MEANING[why]}",
            file=sys.stderr,
            flush=True,
        )

    def summary(self) -> dict[str, dict[str, int]]:
        """{channel: {cause: count}}, for a summary.json."""
        out: dict[str, dict[str, int]] = {}
        for (channel, why), n in sorted(self.counts.items()):
            out.setdefault(channel, {})[why] = n
        return out

    def describe(self) -> str:
        """One sentence of what was refused, or "" (for an error that may be their consequence)."""
        if not self.counts:
            return ""
        by_cause: dict[str, int] = {}
        for (_, why), n in self.counts.items():
            by_cause[why] = by_cause.get(why, 0) + n
        return "this process refused " + "; ".join(f"{n} message(s) {MEANING[w]}" for w, n in by_cause.items())


REFUSALS = Refusals()
"""This process's refusals (one bus, one key per process)."""


def program() -> str:
    """This process's name as a person knows it: fgrl-agent for `python -m fgrl.agent.cli`."""
    main = sys.modules.get("__main__")
    spec = getattr(main, "__spec__", None)
    if spec is not None and spec.name.startswith("fgrl"):
        parts = [p for p in spec.name.split(".") if p not in ("cli", "__main__")]
        return "fgrl-" + parts[-1].removeprefix("fgrl_").removeprefix("fgrl") if parts else "fgrl"
    return Path(sys.argv[0]).name if sys.argv and sys.argv[0] else "fgrl"


def run_key(path: str | None, url: str | None, *, no_auth: bool) -> tuple[bytes | None, str]:
    """The run's key from path (--auth-key) or $FGRL_AUTH_KEY_FILE, and why a process must not
    start (""): a key file it cannot use, or a URL beyond this host without a key."""
    given = path or os.environ.get(KEY_VARIABLE)
    try:
        key = load_key(given) if given else None
    except AuthError as exc:
        return None, f"{'--auth-key' if path else KEY_VARIABLE}: {exc}"
    return key, lan_refusal(url, key, no_auth=no_auth)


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
        message, why = self._check(channel, data)
        if why:
            self.dropped[why] += 1
        return message

    def _check(self, channel: str, data: bytes) -> tuple[bytes | None, str]:
        if not signed(data):
            return None, "unauthenticated"
        message, trailer = data[:-TRAILER_BYTES], data[-TRAILER_BYTES:]
        session, utime, mac = trailer[4:12], trailer[12:20], trailer[20:]
        if not hmac.compare_digest(mac, _mac(self.key, channel, message, session, utime)):
            return None, "bad mac"
        sent = struct.unpack(">q", utime)[0]
        if abs(time.time() * 1e6 - sent) > self.window_s * 1e6:
            return None, "stale"
        if sent <= self._newest.get((session, channel), -1):
            return None, "replayed"
        if len(self._newest) > 4096:  # entries older than the window cannot pass anyway
            horizon = time.time() * 1e6 - self.window_s * 1e6
            self._newest = {s: t for s, t in self._newest.items() if t >= horizon}
        self._newest[(session, channel)] = sent
        return message, ""


def signed(data: bytes) -> bool:
    """Whether a message ends with a trailer (verified or not)."""
    return len(data) >= TRAILER_BYTES and data[-TRAILER_BYTES:][:4] == MAGIC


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
                before = dict(self.verifier.dropped)
                data = self.verifier.verify(ch, data)
                if data is None:
                    REFUSALS.note(ch, next(w for w, n in self.verifier.dropped.items() if n != before[w]))
                    return
            handler(ch, data)

        return self.inner.subscribe(channel, checked)


class KeylessLCM(WrappedLCM):
    """A keyless process's bus: messages pass as they are (a keyless run is a keyless run), but
    signed ones on protected channels are noted: this host lacks the run's key, and what it sends
    is refused by the run's receivers; it says so rather than waiting in silence."""

    def subscribe(self, channel: str, handler):
        def watched(ch: str, data: bytes) -> None:
            if protected(ch) and signed(data):
                REFUSALS.note(ch, "signed, no key here")
            handler(ch, data)

        return self.inner.subscribe(channel, watched)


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
