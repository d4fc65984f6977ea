"""Seeds: every random choice in dipp takes an explicit seed, and derived seeds come from here so
that the same inputs give the same numbers in every process (Python's own str hash is salted)."""

from __future__ import annotations

import zlib

import numpy as np


def stable_hash(text: str) -> int:
    """A 32-bit hash of a string that is the same in every process and on every machine."""
    return zlib.crc32(text.encode())


def derive_seed(*parts: int | str) -> int:
    """A 32-bit seed from a tuple of ints and strings (e.g. a base seed and an episode id)."""
    ints = [p if isinstance(p, int) else stable_hash(p) for p in parts]
    return int(np.random.SeedSequence(ints).generate_state(1)[0])
