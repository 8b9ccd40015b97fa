"""Writing files so that a crash never leaves half of one."""

from __future__ import annotations

import io
import os
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import IO

import torch


class CheckpointError(RuntimeError):
    """A checkpoint could not be written; the previous one is intact."""


TEMPORARY = ".tmp-"
"""What names a temporary file of an atomic write: .<name>.tmp-<random> beside <name>."""


def remove_temporaries(root: Path) -> list[Path]:
    """Removes the temporary files of atomic writes a killed process left under root (none is
    in use: call it before the run's processes start); returns them."""
    left = [p for p in Path(root).rglob(f".*{TEMPORARY}*") if p.is_file()]
    for p in left:
        p.unlink(missing_ok=True)
    return left


def _atomic_write(path: Path, write: Callable[[IO[bytes]], None]) -> None:
    """write() into a temporary file beside path, fsync, then rename it over path."""
    path = Path(path)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}{TEMPORARY}", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as f:
            write(f)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def atomic_torch_save(obj, path: Path) -> None:
    # Serialised in memory first: torch's writer turns a full disk into a cryptic
    # RuntimeError ("unexpected pos"), a plain write into ENOSPC.
    buffer = io.BytesIO()
    torch.save(obj, buffer)
    try:
        _atomic_write(path, lambda f: f.write(buffer.getbuffer()))
    except OSError as exc:
        raise CheckpointError(f"cannot write {path}: {exc.strerror or exc} (the previous file is intact)") from exc


def atomic_write_text(path: Path, text: str) -> None:
    _atomic_write(path, lambda f: f.write(text.encode()))


def atomic_write_bytes(path: Path, data: bytes) -> None:
    _atomic_write(path, lambda f: f.write(data))
