"""ALVAR resolution-5 codec: bit layout, SECDED, orientation, decode error, weaknesses.

Independent references: the worked examples of the project's marker notes
(read from ALVAR's Bitset.cpp / Marker.cpp and its shipped marker images):
nibble 0001 -> 11010010, 0101 -> 01001011, 1111 -> 11111111, id 1 ->
0000000011010010, minimum distance 4 under rotation, mirror pairs 1 <-> 10 and
5 <-> 14, all-white -> id 0 and all-black -> id 255 in ALVAR's decoder; and the
textbook Hamming construction of agvloc.reference.markers.coding (written separately
from the codec's hand-unrolled block).
"""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from agvloc.reference.errors import InvalidArgumentError, ShapeError
from agvloc.reference.markers import codec
from agvloc.reference.markers.codec import (
    ALVAR_MAX_NEW_MARKER_ERROR,
    CODE_CELLS,
    FIXED_CELLS,
    MIRROR_SAFE_IDS,
    alvar_cells,
    alvar_code_bits,
    alvar_content,
    decode_cells,
    hamming84_decode,
    hamming84_encode,
    marker_image,
    mirror_id,
    rotate_content,
)
from agvloc.reference.markers.coding import hamming_encode

ALL_IDS = range(256)


def bits(text: str) -> list[int]:
    return [int(c) for c in text]


# --------------------------------------------------------------------------- layout


@pytest.mark.parametrize(
    ("nibble", "word"),
    [(0b0001, "11010010"), (0b0101, "01001011"), (0b1111, "11111111"), (0b0000, "00000000")],
)
def test_hamming84_worked_examples(nibble: int, word: str) -> None:
    assert hamming84_encode(nibble).tolist() == bits(word)


def test_hamming84_equals_textbook_extended_hamming() -> None:
    for n in range(16):
        data = [(n >> 3) & 1, (n >> 2) & 1, (n >> 1) & 1, n & 1]
        assert hamming84_encode(n).tolist() == hamming_encode(data, extended=True).tolist()


def test_id_1_code_bits() -> None:
    assert alvar_code_bits(1).tolist() == bits("0000000011010010")


def test_cells_layout_of_id_1() -> None:
    cells = alvar_cells(1)
    assert cells.shape == (9, 9) and cells.dtype == np.uint8
    # Two-cell black border.
    border = np.ones((9, 9), dtype=bool)
    border[2:7, 2:7] = False
    assert np.all(cells[border] == 1)
    content = cells[2:7, 2:7]
    assert content[2].tolist() == [0, 1, 0, 1, 0]  # resolution line
    assert content[:, 2].tolist() == [1, 1, 0, 0, 0]  # orientation cells
    # Code bits in raster order over the 16 free cells: first 8 zero, then 11010010.
    assert [int(content[j, i]) for j, i in CODE_CELLS] == bits("0000000011010010")


def test_every_id_has_the_fixed_cells_and_distinct_content() -> None:
    seen = set()
    for mid in ALL_IDS:
        content = alvar_content(mid)
        for (j, i), colour in FIXED_CELLS.items():
            assert content[j, i] == colour
        seen.add(content.tobytes())
    assert len(seen) == 256


def test_min_distance_under_rotation_is_4() -> None:
    words = np.array(
        [rotate_content(alvar_content(m), o).reshape(-1) for m in ALL_IDS for o in range(4)],
        dtype=np.int16,
    )
    dist = (words[:, None, :] != words[None, :, :]).sum(axis=2)
    np.fill_diagonal(dist, 99)
    assert dist.min() == 4


def test_rotation_convention_matches_notes() -> None:
    # canonical (j, i) lands on (j, i), (4-i, j), (4-j, 4-i), (i, 4-j) for o = 0..3.
    canon = np.arange(25).reshape(5, 5)
    for o, where in enumerate(
        [
            lambda j, i: (j, i),
            lambda j, i: (4 - i, j),
            lambda j, i: (4 - j, 4 - i),
            lambda j, i: (i, 4 - j),
        ]
    ):
        phys = rotate_content(canon, o)
        for j, i in itertools.product(range(5), range(5)):
            assert phys[where(j, i)] == canon[j, i]


def test_marker_image_geometry() -> None:
    img = marker_image(37, pixels_per_cell=4, quiet_zone_cells=2)
    assert img.shape == ((9 + 4) * 4,) * 2 and img.dtype == np.uint8
    assert set(np.unique(img).tolist()) == {0, 255}
    assert np.all(img[:8] == 255) and np.all(img[:, -8:] == 255)  # quiet zone
    cells = img[8 + 2 : 8 + 36 : 4, 8 + 2 : 8 + 36 : 4]  # cell centres
    assert np.array_equal(cells == 0, alvar_cells(37) == 1)


# --------------------------------------------------------------------------- decoding


@pytest.mark.parametrize("method", ["strict", "alvar"])
def test_every_id_in_every_rotation_round_trips(method: str) -> None:
    for mid in ALL_IDS:
        for o in range(4):
            full = np.rot90(alvar_cells(mid), o)
            res = decode_cells(full, method=method)  # type: ignore[arg-type]
            assert (res.marker_id, res.orientation, res.status) == (mid, o, "ok")
            assert res.decode_error == 0.0 and res.corrected_bits == 0


def test_every_single_cell_error_is_corrected_strict() -> None:
    for mid in ALL_IDS:
        content = alvar_content(mid)
        for o in range(4):
            phys = rotate_content(content, o)
            for cell in range(25):
                bad = phys.copy().reshape(-1)
                bad[cell] ^= 1
                res = decode_cells(bad.reshape(5, 5))
                assert (res.marker_id, res.orientation) == (mid, o)
                assert res.status == "corrected" and res.corrected_bits == 1
                assert res.decode_error == pytest.approx(1 / 25)


def test_every_single_code_bit_error_is_corrected_alvar() -> None:
    for mid in ALL_IDS:
        content = alvar_content(mid)
        for j, i in CODE_CELLS:
            bad = content.copy()
            bad[j, i] ^= 1
            res = decode_cells(bad, method="alvar")
            assert res.marker_id == mid and res.corrected_bits == 1
            assert res.decode_error == pytest.approx(1 / 25)


def test_every_double_error_is_rejected_strict() -> None:
    rng = np.random.default_rng(5)
    for mid in rng.choice(256, size=24, replace=False):
        content = rotate_content(alvar_content(int(mid)), int(rng.integers(4)))
        for a, b in itertools.combinations(range(25), 2):
            bad = content.copy().reshape(-1)
            bad[[a, b]] ^= 1
            res = decode_cells(bad.reshape(5, 5))
            assert res.marker_id is None and res.status == "too_many_errors"


def test_alvar_double_error_in_one_block_is_rejected() -> None:
    content = alvar_content(77)
    bad = content.copy()
    (j0, i0), (j1, i1) = CODE_CELLS[0], CODE_CELLS[3]  # both in the high nibble's block
    bad[j0, i0] ^= 1
    bad[j1, i1] ^= 1
    res = decode_cells(bad, method="alvar")
    assert res.marker_id is None and res.status == "double_error"


def test_hamming84_decode_corrects_and_detects() -> None:
    for n in range(16):
        word = hamming84_encode(n)
        assert hamming84_decode(word) == (n, 0)
        for pos in range(8):
            w = word.copy()
            w[pos] ^= 1
            assert hamming84_decode(w) == (n, 1)
        for a, b in itertools.combinations(range(8), 2):
            w = word.copy()
            w[[a, b]] ^= 1
            assert hamming84_decode(w) == (None, 2)


# --------------------------------------------------------------------------- weaknesses


def test_alvar_reads_all_white_as_0_and_all_black_as_255() -> None:
    white = decode_cells(np.zeros((5, 5), dtype=np.uint8), method="alvar")
    black = decode_cells(np.ones((5, 5), dtype=np.uint8), method="alvar")
    assert white.marker_id == 0 and white.decode_error == pytest.approx(4 / 25)
    assert black.marker_id == 255 and black.decode_error == pytest.approx(5 / 25)
    # ALVAR accepts a new marker when (margin_error + decode_error) / 2 <= 0.08:
    # with a perfect black frame the all-white interior passes exactly.
    assert (0.0 + white.decode_error) / 2 <= ALVAR_MAX_NEW_MARKER_ERROR + 1e-12
    assert (0.0 + black.decode_error) / 2 > ALVAR_MAX_NEW_MARKER_ERROR


@pytest.mark.parametrize("value", [0, 1])
def test_strict_rejects_uniform_interiors(value: int) -> None:
    res = decode_cells(np.full((5, 5), value, dtype=np.uint8))
    assert res.marker_id is None and res.status == "uniform"
    full = np.ones((9, 9), dtype=np.uint8)
    full[2:7, 2:7] = value
    assert decode_cells(full).status == "uniform"


def test_mirror_pairs_from_the_notes() -> None:
    assert mirror_id(1) == 10 and mirror_id(10) == 1
    assert mirror_id(5) == 14 and mirror_id(14) == 5
    assert all(mirror_id(mirror_id(m)) == m for m in ALL_IDS)
    assert sum(mirror_id(m) == m for m in ALL_IDS) == 16
    assert len(MIRROR_SAFE_IDS) == 16 + (256 - 16) // 2


def test_mirror_image_reads_as_partner_with_zero_error() -> None:
    for mid in ALL_IDS:
        mirrored = alvar_cells(mid)[:, ::-1]
        for method in ("strict", "alvar"):
            res = decode_cells(mirrored, method=method)
            assert res.marker_id == mirror_id(mid) and res.decode_error == 0.0


def test_expected_ids_turn_mirror_images_into_rejections() -> None:
    installed = set(MIRROR_SAFE_IDS)
    for mid in MIRROR_SAFE_IDS:
        res = decode_cells(alvar_cells(mid)[:, ::-1], expected_ids=installed)
        if mirror_id(mid) == mid:
            assert res.marker_id == mid
        else:
            assert res.marker_id is None and res.status == "mirrored"
    other = decode_cells(alvar_cells(200), expected_ids={1, 2})
    assert other.marker_id is None and other.status == "unexpected"


def test_strict_rejects_broken_border() -> None:
    full = alvar_cells(9).copy()
    full[0, 3] = full[8, 5] = 0
    assert decode_cells(full).status == "border"
    full[8, 5] = 1
    assert decode_cells(full).marker_id == 9  # one border error tolerated


# --------------------------------------------------------------------------- bad input


@pytest.mark.parametrize("bad", [-1, 256, 1.0, True, "3", None])
def test_bad_ids(bad: object) -> None:
    with pytest.raises(InvalidArgumentError) as err:
        alvar_cells(bad)  # type: ignore[arg-type]
    assert err.value.argument == "marker_id"


def test_bad_cells() -> None:
    with pytest.raises(ShapeError):
        decode_cells(np.zeros((7, 7)))
    with pytest.raises(InvalidArgumentError):
        decode_cells(np.full((5, 5), 2))
    with pytest.raises(InvalidArgumentError):
        decode_cells(np.full((5, 5), np.nan))
    with pytest.raises(InvalidArgumentError) as err:
        decode_cells(np.zeros((5, 5)), max_errors=2)
    assert err.value.argument == "max_errors"
    with pytest.raises(InvalidArgumentError):
        decode_cells(np.zeros((5, 5)), method="fast")  # type: ignore[arg-type]


@pytest.mark.parametrize(("ppc", "quiet"), [(0, 1), (4, -1), (2.5, 1)])
def test_bad_image_sizes(ppc: object, quiet: object) -> None:
    with pytest.raises(InvalidArgumentError):
        marker_image(3, pixels_per_cell=ppc, quiet_zone_cells=quiet)  # type: ignore[arg-type]


def test_hamming_bad_input() -> None:
    with pytest.raises(InvalidArgumentError):
        hamming84_encode(16)
    with pytest.raises(ShapeError):
        hamming84_decode(np.zeros(7))
    with pytest.raises(InvalidArgumentError):
        hamming84_decode(np.full(8, 3))
    assert codec.ALVAR_GRID_SIZE == 9
