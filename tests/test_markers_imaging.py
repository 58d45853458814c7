"""Eqs 4.1-4.3 against OpenCV: cv2.filter2D, cv2.Sobel, cv2.GaussianBlur / getGaussianKernel."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from agvloc.reference.errors import InvalidArgumentError, ShapeError
from agvloc.reference.markers.imaging import (
    SOBEL_X,
    gaussian_kernel,
    gaussian_smooth,
    sobel_gradient,
    sobel_kernel,
    spatial_operation,
)


@pytest.fixture
def image() -> np.ndarray:
    return np.random.default_rng(0).integers(0, 256, (37, 53)).astype(np.float64)


@pytest.mark.parametrize("shape", [(1, 1), (3, 3), (5, 3), (1, 7), (9, 9)])
def test_spatial_operation_equals_filter2d(image: np.ndarray, shape: tuple[int, int]) -> None:
    kernel = np.random.default_rng(1).normal(size=shape)
    ref = cv2.filter2D(image, cv2.CV_64F, kernel)  # correlation, BORDER_REFLECT_101
    assert np.allclose(spatial_operation(image, kernel), ref, atol=1e-9)


def test_spatial_operation_is_correlation_by_hand() -> None:
    img = np.arange(25, dtype=float).reshape(5, 5)
    k = np.zeros((3, 3))
    k[1, 2] = 1.0  # K[0, +1]: O[u, v] = I[u, v + 1]
    out = spatial_operation(img, k)
    assert np.array_equal(out[:, :4], img[:, 1:])
    assert np.array_equal(out[:, 4], img[:, 3])  # reflect-101 at the right edge


def test_sobel_equals_cv2_sobel(image: np.ndarray) -> None:
    assert SOBEL_X.tolist() == [[-1, 0, 1], [-2, 0, 2], [-1, 0, 1]]
    gx, gy, mag, ang = sobel_gradient(image)
    assert np.allclose(gx, cv2.Sobel(image, cv2.CV_64F, 1, 0, ksize=3))
    assert np.allclose(gy, cv2.Sobel(image, cv2.CV_64F, 0, 1, ksize=3))
    assert np.allclose(mag, np.hypot(gx, gy)) and np.all(np.abs(ang) <= np.pi)
    assert np.array_equal(sobel_kernel(0), SOBEL_X.T)


@pytest.mark.parametrize("sigma", [0.7, 1.2, 2.0, 3.5])
def test_gaussian_equals_opencv(image: np.ndarray, sigma: float) -> None:
    k = gaussian_kernel(sigma)
    n = k.shape[0]
    one_d = cv2.getGaussianKernel(n, sigma, cv2.CV_64F).reshape(-1)
    assert np.allclose(k, np.outer(one_d, one_d), atol=1e-12)
    ref = cv2.GaussianBlur(image, (n, n), sigma, borderType=cv2.BORDER_REFLECT_101)
    assert np.allclose(gaussian_smooth(image, sigma), ref, atol=1e-8)


def test_printed_density_values() -> None:
    g = gaussian_kernel(1.0, 3, normalize=False)
    assert g[1, 1] == pytest.approx(1 / (2 * np.pi))
    assert g[0, 1] == pytest.approx(np.exp(-0.5) / (2 * np.pi))
    assert gaussian_kernel(3.0, normalize=False).sum() == pytest.approx(1.0, abs=0.01)


def test_bad_inputs() -> None:
    with pytest.raises(ShapeError):
        spatial_operation(np.zeros((4, 4)), np.ones((2, 3)))
    with pytest.raises(ShapeError):
        spatial_operation(np.zeros(4), np.ones((3, 3)))
    with pytest.raises(InvalidArgumentError):
        spatial_operation(np.full((4, 4), np.nan), np.ones((3, 3)))
    with pytest.raises(InvalidArgumentError) as err:
        gaussian_kernel(0.0)
    assert err.value.argument == "sigma"
    with pytest.raises(InvalidArgumentError):
        gaussian_kernel(1.0, 4)
    with pytest.raises(InvalidArgumentError):
        sobel_kernel(2)
