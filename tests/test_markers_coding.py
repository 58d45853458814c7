"""Section 4.1.2's coding steps: parity, Hamming, CRC-16 by polynomial division.

Independent references: binascii.crc_hqx (CRC-16/XMODEM, the same generator
x^16 + x^12 + x^5 + 1), the CRC catalogue's check value 0x31C3 for
"123456789", the textbook Hamming(7,4) example 1011 -> 0110011.
"""

from __future__ import annotations

import binascii

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from agvloc.reference.errors import InvalidArgumentError, ShapeError
from agvloc.reference.markers.coding import (
    CRC16_GENERATOR,
    crc16,
    crc_append,
    crc_check,
    crc_remainder,
    even_parity_bit,
    hamming_decode,
    hamming_encode,
    odd_parity_bit,
    polynomial_bits,
)


def test_generator_bits_as_printed() -> None:
    # "which corresponds to the bits-sequence 10001000000100001" (4.1.2)
    assert "".join(map(str, CRC16_GENERATOR)) == "10001000000100001"
    assert polynomial_bits([16, 12, 5, 0]) == CRC16_GENERATOR
    assert polynomial_bits([8, 5, 2, 0]) == (1, 0, 0, 1, 0, 0, 1, 0, 1)  # the CRC-8 example


def test_crc16_check_value() -> None:
    assert crc16(b"123456789") == 0x31C3 == binascii.crc_hqx(b"123456789", 0)


@settings(max_examples=200, deadline=None)
@given(st.binary(max_size=64), st.integers(0, 0xFFFF))
def test_crc16_equals_binascii(data: bytes, initial: int) -> None:
    assert crc16(data, initial) == binascii.crc_hqx(data, initial)


@settings(max_examples=100, deadline=None)
@given(st.lists(st.integers(0, 1), min_size=1, max_size=60), st.integers(0, 76))
def test_crc_detects_any_single_bit_error(bits: list[int], flip: int) -> None:
    word = crc_append(bits)
    assert crc_check(word)
    bad = word.copy()
    bad[flip % bad.size] ^= 1
    assert not crc_check(bad)


def test_crc_remainder_small_hand_example() -> None:
    # 1101 x^3 divided by x^3 + x + 1 (1011): remainder 001 (by hand).
    assert crc_remainder([1, 1, 0, 1], [1, 0, 1, 1]).tolist() == [0, 0, 1]


def test_parity_definitions() -> None:
    # 4.1.2: even parity is 1 when the number of ones is odd.
    assert even_parity_bit([1, 0, 1, 1]) == 1 and odd_parity_bit([1, 0, 1, 1]) == 0
    assert even_parity_bit([1, 1]) == 0 and odd_parity_bit([]) == 1


def test_hamming74_textbook_example() -> None:
    assert hamming_encode([1, 0, 1, 1]).tolist() == [0, 1, 1, 0, 0, 1, 1]
    data, pos = hamming_decode([0, 1, 1, 0, 1, 1, 1])  # error at position 5
    assert data is not None and data.tolist() == [1, 0, 1, 1] and pos == 5


@settings(max_examples=100, deadline=None)
@given(st.lists(st.integers(0, 1), min_size=1, max_size=26), st.data())
def test_hamming_corrects_one_and_detects_two(data: list[int], draw: st.DataObject) -> None:
    word = hamming_encode(data, extended=True)
    n = word.size
    a = draw.draw(st.integers(0, n - 1))
    one = word.copy()
    one[a] ^= 1
    out, pos = hamming_decode(one, extended=True)
    assert out is not None and out.tolist() == data and pos == a + 1
    b = draw.draw(st.integers(0, n - 1).filter(lambda x: x != a))
    two = one.copy()
    two[b] ^= 1
    assert hamming_decode(two, extended=True) == (None, -1)


def test_bad_bits() -> None:
    with pytest.raises(InvalidArgumentError):
        crc_remainder([0, 2, 1])
    with pytest.raises(ShapeError):
        crc_remainder(np.zeros((2, 2), dtype=int))
    with pytest.raises(InvalidArgumentError) as err:
        crc_remainder([1, 0], [0, 1, 1])
    assert err.value.argument == "generator"
    with pytest.raises(InvalidArgumentError):
        hamming_decode([0, 1, 1, 0])  # no k with k + parity bits = 4
    with pytest.raises(InvalidArgumentError):
        crc16("text")  # type: ignore[arg-type]
