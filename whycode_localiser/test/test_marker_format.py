"""The WhyCode ID table, bit order and decoder against the format facts."""

from __future__ import annotations

import numpy as np
import pytest

from whycode_localiser import marker_format as mf


@pytest.mark.parametrize(
    ("hamming", "bits", "count"),
    [(1, 3, 2), (1, 6, 9), (1, 8, 30), (1, 12, 335), (3, 8, 3), (3, 12, 16)],
)
def test_table_sizes_match_the_format_examples(hamming: int, bits: int, count: int) -> None:
    # Execute
    table = mf.CodeTable(bits, hamming)
    # Assert
    assert table.num_ids == count


def test_table_follows_the_acceptance_rule_independently() -> None:
    # Prepare: a literal, unvectorised transcription of the format file's rule.
    bits, hamming = 8, 2

    def rots(c: int) -> list[int]:
        return [mf.rotate_left(c, s, bits) for s in range(bits)]

    accepted: list[int] = []
    ids = {}
    for code in range(1 << bits):
        if code in rots(code)[1:]:
            continue
        d = min((bin(r ^ a).count("1") for r in rots(code) for a in accepted), default=10000)
        if d >= hamming:
            accepted.append(code)
            ids[code] = len(accepted)
        elif d == 0:
            ids[code] = next(i for i, a in enumerate(accepted, 1) if a in rots(code))
    # Execute
    table = mf.CodeTable(bits, hamming, correct=False)
    # Assert
    assert table.codes == accepted
    for code in range(1 << bits):
        assert table.exact_ids[code] == ids.get(code, 0)
        assert table.decode(code).marker_id == ids.get(code, 0)


def test_default_table_first_codes_and_symmetric_codes_invalid() -> None:
    table = mf.CodeTable()
    assert (table.bits, table.hamming, table.num_ids) == (12, 3, 16)
    assert table.codes[0] == 1  # the first non-symmetric code is accepted
    for symmetric in (0, (1 << 12) - 1, 0b010101010101, 0b001001001001):
        assert table.exact_ids[symmetric] == 0  # equal to one of its own rotations


def test_every_rotation_decodes_with_its_shift() -> None:
    table = mf.CodeTable()
    for marker_id, code in enumerate(table.codes, start=1):
        for shift in range(table.bits):
            dec = table.decode(mf.rotate_left(code, shift, table.bits))
            assert dec.marker_id == marker_id
            assert mf.rotate_left(code, dec.shift, table.bits) == mf.rotate_left(
                code, shift, table.bits
            )
            assert dec.corrected_bits == 0


def test_single_bit_errors_are_corrected_never_misread() -> None:
    table = mf.CodeTable(12, 3)
    for marker_id, code in enumerate(table.codes, start=1):
        for shift in range(12):
            read = mf.rotate_left(code, shift, 12)
            for bit in range(12):
                dec = table.decode(read ^ (1 << bit))
                assert dec.marker_id in (0, marker_id)
                assert dec.marker_id == marker_id  # distance 3 makes one error correctable
                assert dec.corrected_bits == 1


def test_without_correction_a_bit_error_is_rejected() -> None:
    table = mf.CodeTable(12, 3, correct=False)
    code = table.code_for_id(5)
    assert table.decode(code ^ 0b100).marker_id == 0


def test_hamming_one_never_corrects() -> None:
    table = mf.CodeTable(8, 1)
    assert table.correctable_bits == 0
    readings = np.arange(256)
    assert all(table.decode(int(r)).marker_id == table.exact_ids[r] for r in readings)


def test_bit_zero_is_most_significant() -> None:
    assert mf.code_bits(0b100000000001, 12) == [1] + [0] * 10 + [1]
    assert mf.bits_to_code(mf.code_bits(1234, 12)) == 1234
    assert mf.rotate_left(0b100000000000, 1, 12) == 1


def test_mirror_and_invert_readings() -> None:
    # A mirrored print reads reversed and inverted; polarity inversion flips every bit.
    assert mf.mirror_code(0b000000001111, 12) == 0b000011111111
    assert mf.invert_code(0b000000001111, 12) == 0b111111110000


@pytest.mark.parametrize(
    "kwargs", [{"bits": 2}, {"bits": 17}, {"bits": 12, "hamming": 0}, {"bits": 8, "hamming": 9}]
)
def test_bad_table_parameters_are_rejected(kwargs: dict[str, int]) -> None:
    with pytest.raises(ValueError, match="must be"):
        mf.CodeTable(**kwargs)


def test_unknown_id_is_rejected() -> None:
    with pytest.raises(ValueError, match=r"not in 1\.\.16"):
        mf.CodeTable().code_for_id(17)


def _mirror_twins_by_brute_force(table: mf.CodeTable) -> dict[int, int]:
    """Independently of the decoder: the one ID within correctable_bits of a mirrored code."""
    twins = {}
    for a in range(1, table.num_ids + 1):
        m = mf.mirror_code(table.code_for_id(a), table.bits)
        near = {
            b
            for b in range(1, table.num_ids + 1)
            for s in range(table.bits)
            if bin(m ^ mf.rotate_left(table.code_for_id(b), s, table.bits)).count("1")
            <= table.correctable_bits
        }
        if len(near) == 1 and near != {a}:
            twins[a] = near.pop()
    return twins


@pytest.mark.parametrize("correct", [True, False])
def test_mirror_twins_of_the_default_table(correct: bool) -> None:
    table = mf.CodeTable(correct=correct)
    reads = mf.mirror_reads(table)
    assert reads == _mirror_twins_by_brute_force(table)
    assert all(reads[b] == a for a, b in reads.items())  # symmetric
    # What the README lists: exact mirrors 2↔9 and 3↔13; one bit off 4↔14 and 11↔12.
    pairs = {(a, b) for a, b in reads.items() if a < b}
    assert pairs == ({(2, 9), (3, 13), (4, 14), (11, 12)} if correct else {(2, 9), (3, 13)})


def test_mirror_conflicts_only_for_pairs_both_in_use() -> None:
    table = mf.CodeTable()
    assert mf.mirror_conflicts(table, [1, 2, 3, 4, 5, 6, 7, 8]) == []
    assert mf.mirror_conflicts(table, [1, 2, 3, 4, 9, 14]) == [(2, 9), (4, 14)]
    assert mf.mirror_conflicts(table, [9, 99]) == []  # 99 is no ID of this table
    assert mf.mirror_conflicts(mf.CodeTable(correct=False), [4, 14, 3, 13]) == [(3, 13)]
