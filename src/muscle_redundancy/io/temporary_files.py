"""Temporary files for atomic writes (written in full, then renamed into place) that become
files people share: results, summaries, caches."""

from __future__ import annotations

import os
import secrets

__all__ = ["create_temporary_file"]


def create_temporary_file(
    directory: str | os.PathLike, prefix: str, suffix: str
) -> tuple[int, str]:
    """A new file in ``directory`` that no other call has opened (like ``tempfile.mkstemp``),
    with the permissions a plain ``open`` gives (0666 less the umask), not mkstemp's owner-only
    0600: it becomes a result file that colleagues on a shared file system must be able to
    read. Returns the open descriptor (binary, for writing) and the path."""
    flags = os.O_WRONLY | os.O_CREAT | os.O_EXCL | getattr(os, "O_BINARY", 0)
    for _ in range(100):
        name = os.path.join(directory, f"{prefix}{secrets.token_hex(8)}{suffix}")
        try:
            return os.open(name, flags, 0o666), name
        except FileExistsError:
            continue
    raise FileExistsError(f"could not create a temporary file in {directory}")
