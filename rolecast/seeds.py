"""Child seeds: every subsystem of a run draws from its own stream of the run's root seed."""

from __future__ import annotations

import hashlib


def child_seed(root: int, *path: object) -> int:
    """A 63-bit seed for the subsystem named by path, stable across processes and versions."""
    text = "/".join([str(root), *map(str, path)]).encode()
    return int.from_bytes(hashlib.blake2b(text, digest_size=8).digest(), "big") >> 1
