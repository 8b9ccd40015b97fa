"""One run per channel prefix on a machine's bus, with or without a private network namespace.

Two runs on one LCM bus with one prefix hear each other's resets, commands and observations
(their robots have the same names). A run claims its prefix with an exclusive lock on a file
named after the network namespace, the LCM URL and the prefix; the kernel lets the lock go
when the launcher ends, however it ends. A new run that did not name its prefix takes the
first free one of fgrl, fgrl-2, fgrl-3, ...; one that named it (or a resumed run, whose prefix
is recorded) is refused while another run holds it.
"""

from __future__ import annotations

import fcntl
import hashlib
import os
import tempfile
from pathlib import Path

LOCKS = Path(tempfile.gettempdir()) / "fgrl-bus-locks"
MAX_CHOICES = 99


class PrefixTaken(RuntimeError):
    """Another run on this machine's bus holds the prefix."""


def _lock_path(prefix: str, lcm_url: str | None) -> Path:
    try:
        namespace = os.stat("/proc/thread-self/ns/net").st_ino  # runs in different namespaces never meet
    except OSError:
        namespace = 0
    key = hashlib.sha256(f"{namespace}|{lcm_url or ''}|{prefix}".encode()).hexdigest()[:24]
    return LOCKS / f"{key}.lock"


def _try(prefix: str, lcm_url: str | None, holder: str) -> int | None:
    """The locked file's descriptor, or None when another process holds it."""
    if not LOCKS.is_dir():
        LOCKS.mkdir(exist_ok=True)
        os.chmod(LOCKS, 0o1777)  # every user's runs lock here (sticky: none removes another's)
    path = _lock_path(prefix, lcm_url)
    try:
        fd, writable = os.open(path, os.O_RDWR | os.O_CREAT, 0o666), True
    except PermissionError:  # another user's lock file: it still locks, read-only
        fd, writable = os.open(path, os.O_RDONLY), False
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        os.close(fd)
        return None
    if writable:
        os.ftruncate(fd, 0)
        os.write(fd, holder.encode())
    return fd


def _holder(prefix: str, lcm_url: str | None) -> str:
    try:
        return _lock_path(prefix, lcm_url).read_text().strip() or "another run"
    except OSError:
        return "another run"


def claim(prefix: str, lcm_url: str | None, *, may_choose: bool, holder: str) -> tuple[str, int]:
    """(the prefix this run holds, the lock's descriptor, kept open for the run's lifetime).
    may_choose: take the next free prefix when `prefix` is held; else PrefixTaken."""
    candidates = [prefix, *(f"{prefix}-{k}" for k in range(2, MAX_CHOICES + 1))] if may_choose else [prefix]
    for candidate in candidates:
        fd = _try(candidate, lcm_url, holder)
        if fd is not None:
            return candidate, fd
    if may_choose:
        raise PrefixTaken(f"prefixes {prefix} to {candidates[-1]} are all held by runs on this bus")
    raise PrefixTaken(
        f"prefix {prefix!r} is held by {_holder(prefix, lcm_url)} on this bus: its resets, commands and "
        "observations would mix with this run's; give another --prefix, or stop that run"
    )
