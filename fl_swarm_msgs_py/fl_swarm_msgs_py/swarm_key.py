"""The swarm key: the shared secret behind the HMAC-SHA256 tag of every federated payload.

Every node of a swarm (agents, aggregator, the in-process runner) reads the same key file with
:func:`load_swarm_key` and passes the bytes to ``wire.encode/decode/encoded_size(auth_key=...)``.
A decoder holding the key rejects untagged and wrongly tagged payloads (``auth_failed``), so a
publisher without the key cannot inject a model, an upload or a round status. The tag proves
membership of the swarm, not freshness: replayed old rounds are refused by the round numbers.

Make a key with ``head -c 32 /dev/urandom > swarm.key && chmod 600 swarm.key`` (any bytes; trailing
CR/LF are not part of the key, so ``openssl rand -hex 32 > swarm.key`` works too).
"""

from __future__ import annotations

import stat
from dataclasses import dataclass
from pathlib import Path
from typing import Final

MIN_KEY_BYTES: Final = 16
"""Shorter keys are accepted with a warning (HMAC-SHA256 wants >= 32 random bytes)."""


class SwarmKeyError(ValueError):
    """The swarm key file is missing, unreadable or empty."""


@dataclass(frozen=True)
class SwarmKey:
    """A loaded key and what is worth warning about (the caller logs the warnings)."""

    key: bytes
    path: str
    warnings: tuple[str, ...] = ()


def load_swarm_key(path: str | Path) -> SwarmKey:
    """The key in ``path`` (trailing CR/LF stripped); :class:`SwarmKeyError` if there is none.

    Warns (in ``SwarmKey.warnings``) when the file is readable or writable by others, or when
    the key is shorter than :data:`MIN_KEY_BYTES`.
    """
    file = Path(path)
    try:
        mode = file.stat().st_mode
        if not stat.S_ISREG(mode):
            raise SwarmKeyError(f"{file} is not a regular file")
        key = file.read_bytes().rstrip(b"\r\n")
    except OSError as exc:
        raise SwarmKeyError(f"cannot read swarm key {file}: {exc.strerror or exc}") from exc
    if not key:
        raise SwarmKeyError(f"swarm key file {file} is empty")
    warnings = []
    if mode & (stat.S_IROTH | stat.S_IWOTH):
        warnings.append(
            f"swarm key {file} is accessible to every user (mode {stat.filemode(mode)}); "
            f"chmod 600 it"
        )
    if len(key) < MIN_KEY_BYTES:
        warnings.append(f"swarm key {file} has only {len(key)} bytes; use at least 32 random bytes")
    return SwarmKey(key=key, path=str(file), warnings=tuple(warnings))


def optional_swarm_key(path: str) -> SwarmKey | None:
    """The key in ``path`` (a node's ``swarm_key_file`` parameter), or None for '' (no key:
    federated messages are not authenticated)."""
    return load_swarm_key(path) if path else None


def swarm_key_file_problem(path: str) -> str | None:
    """The check of a ``swarm_key_file`` parameter (:mod:`fl_swarm_msgs_py.parameters`): ''
    or a key file that loads."""
    try:
        optional_swarm_key(path)
    except SwarmKeyError as error:
        return f": {error}"
    return None
