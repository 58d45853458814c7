"""The coding steps of thesis section 4.1.2: parity, Hamming correction, CRC by polynomial division.

The thesis describes ARTag's decoding chain (FEC by the Hamming algorithm,
then a CRC-16 with generator x^16 + x^12 + x^5 + 1). ARTag is not what ran:
the thesis's ``ar_track_alvar`` reads ALVAR markers, whose only redundancy is
two extended Hamming(8,4) words and no CRC (see
:mod:`agvloc.reference.markers.codec`, and the errata). These functions implement the
steps as 4.1.2 describes them, on bit lists, so that they can be checked
against independent implementations (``binascii.crc_hqx`` for the CRC, the
textbook Hamming(7,4) example, the ALVAR codec for the extended code).

Bits are sequences of 0/1 integers, most significant (first transmitted)
first.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray

from agvloc.reference.errors import InvalidArgumentError, ShapeError
from agvloc.reference.validation import as_bool, as_int

__all__ = [
    "CRC16_GENERATOR",
    "MAX_DEGREE",
    "crc16",
    "crc_append",
    "crc_check",
    "crc_remainder",
    "even_parity_bit",
    "hamming_decode",
    "hamming_encode",
    "odd_parity_bit",
    "polynomial_bits",
]

#: x^16 + x^12 + x^5 + 1 as the bit string 10001000000100001 (4.1.2).
CRC16_GENERATOR: tuple[int, ...] = tuple(int(c) for c in "10001000000100001")


#: Highest accepted exponent of :func:`polynomial_bits` (the generator has degree + 1 bits);
#: CRC generators in use have degree 64 at most.
MAX_DEGREE = 4096


def _bits(value: ArrayLike, name: str, *, allow_empty: bool = True) -> NDArray[np.uint8]:
    """A 1-D sequence of the integers 0 and 1 (int or uint dtype; bools, floats, strings
    refused: a bit is an integer here, as the thesis writes them)."""
    if isinstance(value, str | bytes):
        raise InvalidArgumentError(name, "expected a sequence of bits 0 and 1, got a string")
    try:
        arr = np.asarray(value)
    except (TypeError, ValueError, OverflowError):
        raise InvalidArgumentError(name, "not a sequence of bits 0 and 1") from None
    if arr.ndim != 1:
        raise ShapeError(name, f"expected a 1-D bit sequence, got shape {arr.shape}")
    if arr.size == 0 and not allow_empty:
        raise InvalidArgumentError(name, "must not be empty")
    if arr.size and (arr.dtype.kind not in "iu" or not np.all((arr == 0) | (arr == 1))):
        raise InvalidArgumentError(name, "must hold only the integers 0 and 1")
    return arr.astype(np.uint8)


def even_parity_bit(bits: ArrayLike) -> int:
    """The even-parity bit of 4.1.2: 1 if the number of ones is odd, else 0.

    Appending it makes the number of ones even.
    """
    return int(np.count_nonzero(_bits(bits, "bits")) & 1)


def odd_parity_bit(bits: ArrayLike) -> int:
    """The odd-parity bit of 4.1.2: 1 if the number of ones is even, else 0."""
    return 1 - even_parity_bit(bits)


def _n_parity(k: int) -> int:
    r = 0
    while (1 << r) < k + r + 1:
        r += 1
    return r


def hamming_encode(data: ArrayLike, *, extended: bool = False) -> NDArray[np.uint8]:
    """Hamming code word of ``data``: parity bits at positions 1, 2, 4, 8, ... (1-based).

    Each parity bit at position ``2^i`` makes even the parity of all positions
    whose index has bit ``i`` set ("with more parity bits, the Hamming
    algorithm is able to detect the locations of detected errors", 4.1.2).
    ``extended`` appends the overall even parity (SECDED: single error
    correction, double error detection), which is the Hamming(8,4) block of
    ALVAR for 4 data bits.
    """
    extended = as_bool(extended, "extended")
    d = _bits(data, "data", allow_empty=False)
    k = d.size
    r = _n_parity(k)
    n = k + r
    word = np.zeros(n, dtype=np.uint8)
    data_pos = [p for p in range(1, n + 1) if p & (p - 1)]
    word[np.array(data_pos) - 1] = d
    for i in range(r):
        p = 1 << i
        covered = [q for q in range(1, n + 1) if q & p and q != p]
        word[p - 1] = int(np.bitwise_xor.reduce(word[np.array(covered) - 1]))
    if extended:
        word = np.append(word, np.uint8(np.count_nonzero(word) & 1))
    return word


def hamming_decode(
    word: ArrayLike, *, extended: bool = False
) -> tuple[NDArray[np.uint8] | None, int]:
    """Decode a Hamming word -> ``(data | None, error_position)``.
    Thesis 4.1.2 (Hamming correction).

    The syndrome, the XOR of the (1-based) positions holding a one, is the
    position of a single error (0 = none), which is corrected. With
    ``extended``: a nonzero syndrome with even overall parity is a double
    error, reported as ``(None, -1)``; an odd overall parity with zero
    syndrome is an error in the overall parity bit itself (position n + 1).
    """
    extended = as_bool(extended, "extended")
    w = _bits(word, "word", allow_empty=False).copy()
    n = w.size - 1 if extended else w.size
    if not any(k + _n_parity(k) == n for k in range(1, n)):
        raise InvalidArgumentError("word", f"length {w.size} is not a Hamming code length")
    syndrome = 0
    for pos in range(1, n + 1):
        if w[pos - 1]:
            syndrome ^= pos
    position = syndrome
    if extended:
        overall = int(np.count_nonzero(w) & 1)
        if syndrome and not overall:
            return None, -1
        if overall and not syndrome:
            position = n + 1
    if 0 < position <= n:
        w[position - 1] ^= 1
    elif position > n + (1 if extended else 0):
        raise InvalidArgumentError("word", f"syndrome {syndrome} points outside the word")
    data_pos = [p for p in range(1, n + 1) if p & (p - 1)]
    return w[np.array(data_pos) - 1], position


def polynomial_bits(exponents: Sequence[int]) -> tuple[int, ...]:
    """Generator bits (MSB first) of the polynomial with the given exponents.
    Thesis 4.1.2 (the CRC's generator polynomial).

    ``polynomial_bits([16, 12, 5, 0]) == CRC16_GENERATOR``. Exponents are integers in
    ``0..MAX_DEGREE`` (4096).
    """
    if isinstance(exponents, str | bytes) or not isinstance(exponents, Iterable):
        raise InvalidArgumentError("exponents", "expected a sequence of integer exponents")
    exps = {as_int(e, "exponents", minimum=0, maximum=MAX_DEGREE) for e in exponents}
    if not exps:
        raise InvalidArgumentError("exponents", "need at least one exponent")
    deg = max(exps)
    return tuple(1 if (deg - i) in exps else 0 for i in range(deg + 1))


def crc_remainder(
    bits: ArrayLike, generator: Sequence[int] = CRC16_GENERATOR, *, append_zeros: bool = True
) -> NDArray[np.uint8]:
    """Remainder of the polynomial division of ``bits`` by ``generator`` (XOR arithmetic).

    As 4.1.2 describes it: ``n`` zero bits are appended to the dividend
    (``n`` = degree of the generator), the divisor's most significant bit is
    aligned with the dividend's leading one and XORed in (Table 4.1), and the
    last ``n`` bits left are the checksum. With ``append_zeros=False`` the
    dividend is taken as is (to check a message that already carries its
    CRC: remainder zero means valid).
    """
    append_zeros = as_bool(append_zeros, "append_zeros")
    gen = _bits(np.asarray(generator), "generator", allow_empty=False)
    if gen[0] != 1 or gen.size < 2:
        raise InvalidArgumentError("generator", "must start with a one and have degree >= 1")
    n = gen.size - 1
    msg = _bits(bits, "bits")
    work = np.concatenate([msg, np.zeros(n, dtype=np.uint8)]) if append_zeros else msg.copy()
    if work.size < gen.size:
        return np.concatenate([np.zeros(n - work.size, dtype=np.uint8), work])
    for i in range(work.size - n):
        if work[i]:
            work[i : i + gen.size] ^= gen
    return work[-n:].copy()


def crc_append(bits: ArrayLike, generator: Sequence[int] = CRC16_GENERATOR) -> NDArray[np.uint8]:
    """``bits`` followed by their CRC remainder (the transmitted code word).
    Thesis 4.1.2 (CRC by polynomial division)."""
    msg = _bits(bits, "bits")
    return np.concatenate([msg, crc_remainder(msg, generator)])


def crc_check(word: ArrayLike, generator: Sequence[int] = CRC16_GENERATOR) -> bool:
    """True when ``word`` (message + CRC) divides by ``generator`` with remainder 0
    ("the tag ... is labeled as valid", 4.1.2)."""
    return not np.any(crc_remainder(_bits(word, "word"), generator, append_zeros=False))


def crc16(data: bytes, initial: int = 0) -> int:
    """CRC-16 with generator x^16 + x^12 + x^5 + 1 over bytes, MSB first, by division.
    Thesis 4.1.2 (CRC-16, generator x^16 + x^12 + x^5 + 1).

    With ``initial = 0`` this is CRC-16/XMODEM, equal to
    ``binascii.crc_hqx(data, 0)`` (tested); a nonzero ``initial`` register is
    XORed into the first 16 dividend bits, as ``crc_hqx(data, initial)``.
    """
    if not isinstance(data, (bytes, bytearray, memoryview)):
        raise InvalidArgumentError("data", f"must be bytes, got {type(data).__name__}")
    initial = as_int(initial, "initial", minimum=0, maximum=0xFFFF)
    raw = (
        np.unpackbits(np.frombuffer(bytes(data), dtype=np.uint8))
        if len(data)
        else np.zeros(0, dtype=np.uint8)
    )
    msg = np.concatenate([raw, np.zeros(16, dtype=np.uint8)])
    init_bits = np.array([(initial >> (15 - i)) & 1 for i in range(16)], dtype=np.uint8)
    msg[:16] ^= init_bits
    rem = crc_remainder(msg, CRC16_GENERATOR, append_zeros=False)
    return int("".join(str(int(b)) for b in rem), 2)
