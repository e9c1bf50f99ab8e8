"""WhyCode marker format: geometry and the rotation-invariant ID table (the one source of both).

Geometry is given in the original generator's sheet units (the outer black disc has radius
700); every other module uses the ratios below, so a printed WhyCode marker and ours agree.

Bit coding (Manchester necklace): ``bits`` sectors of ``2π / bits``; bit 0 is the most
significant bit, its sector starts at +x (3 o'clock on the printed face) and bits run
counter-clockwise as seen on the printed face. A 1 bit is white in the first half of its sector
(going counter-clockwise) and black in the second; a 0 bit is the reverse.

The ID table is built exactly as the original: codes are visited in increasing order; a code
equal to one of its non-trivial rotations is invalid; any other code is accepted as the next ID
when its smallest Hamming distance (over its rotations) to every accepted code is at least
``hamming``, takes that code's ID when the distance is 0 (it is a rotation), and is undecodable
otherwise. IDs start at 1; 0 means undecodable.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt

# --- Geometry, as ratios of the outer black disc radius (sheet units / 700). ---------------
SHEET_UNITS_OUTER_RADIUS = 700.0
"""Outer black disc radius in sheet units; its diameter is the physical marker diameter."""
OUTER_RADIUS = 1.0
"""Outer edge of the black ring (r = 700)."""
RING_INNER_RADIUS = 420.0 / 700.0
"""Inner edge of the black ring = outer edge of the code annulus (r = 420)."""
CODE_INNER_RADIUS = 240.0 / 700.0
"""Inner edge of the code annulus = edge of the white centre (r = 240)."""
CODE_SAMPLE_RADIUS = 330.0 / 700.0
"""Where the original detector samples the code (0.33 / 0.70 of the outer radius)."""
CUT_RADIUS = 899.0 / 700.0
"""Thin cutting circle of the printed sheet (r = 899): paper is white out to here."""
SHEET_HALF_SIZE = 900.0 / 700.0
"""Half the square sheet (1800 × 1800 units): sheet side = 9/7 × disc diameter."""
DARK_AREA_FRACTION = (1.0 - RING_INNER_RADIUS**2) + 0.5 * (
    RING_INNER_RADIUS**2 - CODE_INNER_RADIUS**2
)
"""Fraction of the outer disc that is black: the ring plus half of the code annulus (≈ 0.76)."""

DEFAULT_BITS = 12
DEFAULT_HAMMING = 3
MAX_BITS = 16


def rotate_left(code: int, shift: int, bits: int) -> int:
    """Cyclic left shift of a ``bits``-bit code (bit 0 = MSB moves to the end)."""
    shift %= bits
    mask = (1 << bits) - 1
    return ((code << shift) | (code >> (bits - shift))) & mask


def code_bits(code: int, bits: int) -> list[int]:
    """The bits of ``code`` in sector order: element k is bit k (bit 0 = most significant)."""
    return [(code >> (bits - 1 - k)) & 1 for k in range(bits)]


def bits_to_code(values: list[int] | npt.NDArray[np.integer]) -> int:
    """Inverse of :func:`code_bits`: element 0 becomes the most significant bit."""
    code = 0
    for v in values:
        code = (code << 1) | (1 if int(v) else 0)
    return code


def mirror_code(code: int, bits: int) -> int:
    """What a mirrored print of ``code`` reads as: sector order reversed, each bit inverted."""
    reversed_bits = code_bits(code, bits)[::-1]
    return bits_to_code([1 - b for b in reversed_bits])


def invert_code(code: int, bits: int) -> int:
    """What a print with black and white swapped in the code ring reads as."""
    return code ^ ((1 << bits) - 1)


def _popcount(values: npt.NDArray[np.int64]) -> npt.NDArray[np.int64]:
    return np.bitwise_count(values).astype(np.int64)


@dataclass(frozen=True)
class Decoded:
    """One code-ring reading looked up in a :class:`CodeTable`.

    ``marker_id`` is 0 when undecodable. ``shift`` is the number of sectors the reading started
    after bit 0 (``rotate_left(printed, shift) == read``); ``corrected_bits`` is the Hamming
    distance from the read code to the printed one (0 for an exact read).
    """

    marker_id: int
    shift: int
    corrected_bits: int


@dataclass
class CodeTable:
    """The rotation-invariant WhyCode ID table for ``bits`` and ``hamming``, plus a decoder.

    ``correct`` enables nearest-code correction of up to ``(hamming - 1) // 2`` misread bits;
    a reading within that radius of exactly one ID is corrected, anything else is rejected.
    """

    bits: int = DEFAULT_BITS
    hamming: int = DEFAULT_HAMMING
    correct: bool = True
    codes: list[int] = field(init=False)
    """``codes[id - 1]`` is the code printed for ``id``."""
    exact_ids: npt.NDArray[np.int64] = field(init=False, repr=False)
    """For every possible reading, the ID of the original table (0 = undecodable)."""
    _lookup_id: npt.NDArray[np.int64] = field(init=False, repr=False)
    _lookup_shift: npt.NDArray[np.int64] = field(init=False, repr=False)
    _lookup_dist: npt.NDArray[np.int64] = field(init=False, repr=False)

    def __post_init__(self) -> None:
        if not 3 <= self.bits <= MAX_BITS:
            raise ValueError(f"bits must be in 3..{MAX_BITS}, got {self.bits}")
        if not 1 <= self.hamming <= self.bits:
            raise ValueError(f"hamming must be in 1..bits ({self.bits}), got {self.hamming}")
        self._build()

    @property
    def num_ids(self) -> int:
        return len(self.codes)

    @property
    def correctable_bits(self) -> int:
        return (self.hamming - 1) // 2 if self.correct else 0

    def code_for_id(self, marker_id: int) -> int:
        if not 1 <= marker_id <= self.num_ids:
            raise ValueError(
                f"ID {marker_id} not in 1..{self.num_ids} for {self.bits} bits, "
                f"hamming {self.hamming}"
            )
        return self.codes[marker_id - 1]

    def _build(self) -> None:
        n = 1 << self.bits
        all_codes = np.arange(n, dtype=np.int64)
        # rotations[c, s] = rotate_left(c, s)
        shifts = np.arange(self.bits, dtype=np.int64)
        mask = n - 1
        rotations = (all_codes[:, None] << shifts) | (all_codes[:, None] >> (self.bits - shifts))
        rotations &= mask
        symmetric = (rotations[:, 1:] == all_codes[:, None]).any(axis=1)
        exact = np.zeros(n, dtype=np.int64)
        accepted: list[int] = []
        accepted_arr = np.zeros(0, dtype=np.int64)
        for code in range(n):
            if symmetric[code]:
                continue
            if accepted:
                dist = int(_popcount(rotations[code][:, None] ^ accepted_arr[None, :]).min())
            else:
                dist = 10000  # the original's "no code yet": the first valid code is accepted
            if dist >= self.hamming:
                accepted.append(code)
                accepted_arr = np.asarray(accepted, dtype=np.int64)
                exact[code] = len(accepted)
            elif dist == 0:
                # A rotation of an accepted code: find which one.
                hit = np.nonzero((rotations[code][:, None] == accepted_arr[None, :]).any(axis=0))
                exact[code] = int(hit[0][0]) + 1
        self.codes = accepted
        self.exact_ids = exact
        self._build_decoder(rotations, accepted_arr)

    def _build_decoder(
        self, rotations: npt.NDArray[np.int64], accepted: npt.NDArray[np.int64]
    ) -> None:
        n = 1 << self.bits
        lookup_id = np.zeros(n, dtype=np.int64)
        lookup_shift = np.zeros(n, dtype=np.int64)
        lookup_dist = np.full(n, self.bits + 1, dtype=np.int64)
        if accepted.size:
            # printed_rot[a, s] = rotate_left(accepted[a], s): the reading that starts s sectors
            # after bit 0 of ID a + 1.
            flat = rotations[accepted].reshape(-1)  # (A * bits,)
            ids_of_flat = np.repeat(np.arange(1, accepted.size + 1), self.bits)
            chunk = max(1, 4_000_000 // flat.size)
            for start in range(0, n, chunk):
                readings = np.arange(start, min(n, start + chunk), dtype=np.int64)
                dist = _popcount(readings[:, None] ^ flat[None, :])  # (chunk, A * bits)
                best = dist.min(axis=1)
                best_idx = dist.argmin(axis=1)
                # Correct only when the nearest candidates all belong to one ID.
                is_best = dist == best[:, None]
                id_min = np.where(is_best, ids_of_flat[None, :], accepted.size + 1).min(axis=1)
                id_max = np.where(is_best, ids_of_flat[None, :], 0).max(axis=1)
                ok = ((id_min == id_max) & (best <= self.correctable_bits)) | (best == 0)
                sl = slice(int(readings[0]), int(readings[-1]) + 1)
                lookup_id[sl] = np.where(ok, ids_of_flat[best_idx], 0)
                lookup_shift[sl] = np.where(ok, best_idx % self.bits, 0)
                lookup_dist[sl] = np.where(ok, best, self.bits + 1)
        self._lookup_id = lookup_id
        self._lookup_shift = lookup_shift
        self._lookup_dist = lookup_dist

    def decode(self, reading: int) -> Decoded:
        """Look up a code-ring reading (bit 0 of the reading = first sector read)."""
        if not 0 <= reading < (1 << self.bits):
            raise ValueError(f"reading {reading} out of range for {self.bits} bits")
        marker_id = int(self._lookup_id[reading])
        if marker_id == 0:
            return Decoded(0, 0, 0)
        return Decoded(marker_id, int(self._lookup_shift[reading]), int(self._lookup_dist[reading]))


def mirror_reads(table: CodeTable) -> dict[int, int]:
    """``{id: other}`` for every ID whose mirrored print decodes as a *different* valid ID.

    Read with the table's own decoder, so with error correction on, a mirror one bit away from
    another ID's code counts too. Mirroring preserves Hamming distances and maps rotations to
    rotations, so the relation is symmetric: ``mirror_reads(t)[a] == b`` iff ``[b] == a``.
    A WhyCode-compatible table cannot avoid such pairs; only using both IDs at once is unsafe.
    """
    reads = {}
    for marker_id in range(1, table.num_ids + 1):
        other = table.decode(mirror_code(table.code_for_id(marker_id), table.bits)).marker_id
        if other not in (0, marker_id):
            reads[marker_id] = other
    return reads


def mirror_conflicts(table: CodeTable, ids: Iterable[int]) -> list[tuple[int, int]]:
    """Pairs ``(a, b)``, ``a < b``, of IDs both in ``ids`` where a mirrored print of one reads as
    the other (IDs outside the table are ignored)."""
    in_use = set(ids)
    reads = mirror_reads(table)
    return sorted({(min(a, b), max(a, b)) for a, b in reads.items() if a in in_use and b in in_use})
