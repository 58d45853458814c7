"""Tests of agvloc.reference.markers.synthetic.add_pixel_noise: the thesis's camera noise
(section 7.3.2, Table 7.3), the one noise function of the project (the golden sets'
noisy frames are its output: tests/test_golden.py checks them bit for bit)."""

from __future__ import annotations

import numpy as np
import pytest

from agvloc.reference.errors import InvalidArgumentError
from agvloc.reference.markers.synthetic import THESIS_PIXEL_NOISE, add_pixel_noise


def test_noise_has_the_thesis_standard_deviation():
    img = np.full((400, 400, 3), 128, np.uint8)
    noisy = add_pixel_noise(img, rng=3).astype(float)
    # N(0, 0.007) on 0..1 is 1.785 grey levels; rounding adds variance 1/12.
    expected = np.hypot(THESIS_PIXEL_NOISE * 255, np.sqrt(1 / 12))
    assert noisy.std() == pytest.approx(expected, rel=0.02)
    assert noisy.mean() == pytest.approx(128.0, abs=0.02)
    # independent per channel: correlation between channels ~ 0
    corr = np.corrcoef(noisy[..., 0].ravel(), noisy[..., 1].ravel())[0, 1]
    assert abs(corr) < 0.01


def test_noise_is_the_documented_float32_formula():
    # rint(clip(image / 255 + sigma z, 0, 1) * 255) in float32, z the generator's float32
    # standard normals in C order: worked here with the same stream, step by step.
    img = np.arange(48, dtype=np.uint8).reshape(4, 4, 3) * 5
    z = np.random.default_rng(7).standard_normal(img.shape, dtype=np.float32)
    by_hand = np.rint(
        np.clip(img.astype(np.float32) / np.float32(255) + z * np.float32(0.05), 0, 1)
        * np.float32(255)
    ).astype(np.uint8)
    np.testing.assert_array_equal(add_pixel_noise(img, 0.05, rng=7), by_hand)


def test_noise_takes_float_frames_like_their_uint8_twin():
    # a synthetic frame (float64 grey levels) and its uint8 copy give the same frame
    img = np.random.default_rng(1).integers(0, 256, (32, 32)).astype(np.uint8)
    np.testing.assert_array_equal(
        add_pixel_noise(img.astype(float), rng=9), add_pixel_noise(img, rng=9)
    )


def test_noise_is_seeded_and_clipped():
    img = np.zeros((64, 64, 3), np.uint8)
    img[:, 32:] = 255
    a, b, c = (add_pixel_noise(img, rng=s) for s in (1, 1, 2))
    np.testing.assert_array_equal(a, b)
    assert np.any(a != c)
    assert a[:, :32].min() == 0 and a[:, 32:].max() == 255  # clipped, not wrapped
    assert a[:, 32:].min() > 240
    np.testing.assert_array_equal(add_pixel_noise(img, 0.0), img)
    gen = np.random.default_rng(5)
    np.testing.assert_array_equal(add_pixel_noise(img, rng=gen), add_pixel_noise(img, rng=5))
    # sigma 0 rounds half to even and clips a float frame
    np.testing.assert_array_equal(
        add_pixel_noise(np.array([[-3.0, 2.5, 3.5, 300.0]]), 0.0),
        np.array([[0, 2, 4, 255]], np.uint8),
    )


def test_a_seed_is_never_taken_for_sigma():
    with pytest.raises(TypeError):
        # a third positional argument, on purpose: the call that must fail
        add_pixel_noise(np.zeros((4, 4), np.uint8), 0.007, 3)  # type: ignore[call-arg]


def test_noise_rejects_bad_input():
    with pytest.raises(InvalidArgumentError) as exc:
        add_pixel_noise(np.full((4, 4), np.nan))
    assert exc.value.argument == "image"
    for sigma in (-0.1, float("nan")):
        with pytest.raises(InvalidArgumentError) as exc:
            add_pixel_noise(np.zeros((4, 4), np.uint8), sigma, rng=0)
        assert exc.value.argument == "sigma"
    with pytest.raises(InvalidArgumentError) as exc:
        add_pixel_noise(np.zeros((4, 4), np.uint8), rng=-1)
    assert exc.value.argument == "rng"
