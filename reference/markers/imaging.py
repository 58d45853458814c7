"""The image equations of thesis section 4.1.1: spatial operation, Sobel and Gaussian kernels.

- Eq 4.1, the spatial operation: ``O[u, v] = sum_{(i, j) in W} I[u + i, v + j] K[i, j]``.
  As printed this is a *correlation* (the kernel is not flipped), although the
  text calls ``K`` a convolution kernel; for the symmetric Gaussian the two
  coincide, for the antisymmetric Sobel kernel convolution flips the sign.
  :func:`spatial_operation` implements eq 4.1 literally (``u`` the row,
  ``v`` the column, ``i, j`` from ``-r`` to ``r`` for a ``(2r+1)``-square
  window, ``K[i, j]`` indexed from the window centre), which is what
  ``cv2.filter2D`` computes (tested), with the same border rule
  (``BORDER_REFLECT_101``: ``gfedcb|abcdefgh|gfedcba``).
- Eq 4.2, the Sobel kernel ``[[-1, 0, 1], [-2, 0, 2], [-1, 0, 1]]``: with eq
  4.1 it gives the derivative along the columns (image x), as
  ``cv2.Sobel(I, CV_64F, 1, 0, ksize=3)``; its transpose gives y.
- Eq 4.3, the Gaussian ``G(x, y, sigma) = exp(-(x^2 + y^2) / (2 sigma^2)) /
  (2 pi sigma^2)``: sampled at integer offsets it sums to about 1 only for
  sigma above about 0.8 px; :func:`gaussian_kernel` normalizes the sampled
  kernel (``normalize=True``, as ``cv2.getGaussianKernel`` does), or returns
  the printed density samples.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

from agvloc.reference.errors import InvalidArgumentError, ShapeError
from agvloc.reference.validation import as_array, as_bool, as_int, as_positive

__all__ = [
    "SOBEL_X",
    "gaussian_kernel",
    "gaussian_smooth",
    "sobel_gradient",
    "sobel_kernel",
    "spatial_operation",
]

#: Eq 4.2.
SOBEL_X: NDArray[np.float64] = np.array([[-1.0, 0.0, 1.0], [-2.0, 0.0, 2.0], [-1.0, 0.0, 1.0]])
SOBEL_X.setflags(write=False)


def _reflect101(index: NDArray[np.intp], n: int) -> NDArray[np.intp]:
    """OpenCV's BORDER_REFLECT_101 for indices any distance outside [0, n)."""
    if n == 1:
        return np.zeros_like(index)
    period = 2 * (n - 1)
    m = np.mod(index, period)
    return np.where(m >= n, period - m, m)


def spatial_operation(image: ArrayLike, kernel: ArrayLike) -> NDArray[np.float64]:
    """Eq 4.1: ``O[u, v] = sum_{i, j} I[u + i, v + j] K[i, j]`` over a centred odd window.

    Parameters
    ----------
    image:
        ``(H, W)`` array of real numbers (grey image).
    kernel:
        ``(w, w')`` with odd sides; ``K[i, j]`` of the equation is
        ``kernel[i + r, j + r']`` (``r = w // 2``).

    Returns
    -------
    ``(H, W)`` float64 output; pixels outside the image are read by
    reflection about the edge pixel (BORDER_REFLECT_101, OpenCV's default).

    Raises
    ------
    ShapeError
        If the image is not 2-D or a kernel side is even.
    NonFiniteError
        If the image or kernel holds NaN/inf.
    """
    img = as_array(image, "image", (None, None))
    k = as_array(kernel, "kernel", (None, None))
    if img.size == 0:
        raise InvalidArgumentError("image", "empty image")
    kh, kw = k.shape
    if kh % 2 == 0 or kw % 2 == 0:
        raise ShapeError("kernel", f"sides must be odd (a centred window), got {k.shape}")
    h, w = img.shape
    rh, rw = kh // 2, kw // 2
    rows = _reflect101(np.arange(-rh, h + rh), h)
    cols = _reflect101(np.arange(-rw, w + rw), w)
    padded = img[np.ix_(rows, cols)]
    out = np.zeros((h, w))
    for i in range(-rh, rh + 1):
        for j in range(-rw, rw + 1):
            coef = k[i + rh, j + rw]
            if coef != 0.0:
                out += coef * padded[rh + i : rh + i + h, rw + j : rw + j + w]
    return out


def sobel_kernel(axis: int = 1) -> NDArray[np.float64]:
    """Eq 4.2 (``axis=1``: derivative along columns, image x) or its transpose (``axis=0``)."""
    axis = as_int(axis, "axis", minimum=0, maximum=1)
    if axis not in (0, 1):
        raise InvalidArgumentError("axis", f"must be 0 (rows, y) or 1 (columns, x), got {axis!r}")
    return SOBEL_X.copy() if axis == 1 else SOBEL_X.T.copy()


def sobel_gradient(
    image: ArrayLike,
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """Gradient by eqs 4.1-4.2: ``(gx, gy, magnitude, direction)``.

    ``gx`` along columns (x right), ``gy`` along rows (y down), magnitude
    ``hypot(gx, gy)``, direction ``atan2(gy, gx)`` in (-pi, pi] (image axes):
    the "gradient direction and magnitude of each pixel" of 4.1.1.
    """
    gx = spatial_operation(image, SOBEL_X)
    gy = spatial_operation(image, SOBEL_X.T)
    return gx, gy, np.hypot(gx, gy), np.arctan2(gy, gx)


def gaussian_kernel(
    sigma: float, size: int | None = None, *, normalize: bool = True
) -> NDArray[np.float64]:
    """Eq 4.3 sampled on a ``size x size`` integer grid centred on 0.

    ``size`` defaults to ``2 ceil(3 sigma) + 1`` (99.7 % of the mass per
    axis). With ``normalize`` the samples are scaled to sum to 1 (a smoothing
    kernel must preserve the mean grey level); without it they are the
    printed density values ``exp(-(x^2 + y^2)/(2 sigma^2)) / (2 pi sigma^2)``.

    Raises
    ------
    InvalidArgumentError
        For a non-positive sigma or an even or non-positive size.
    """
    normalize = as_bool(normalize, "normalize")
    s = as_positive(sigma, "sigma")
    # Below 1e-3 px the kernel is a delta whose exponent underflows to 0/0; above 1e3 px
    # it has over 10^7 entries.
    if not 1e-3 <= s <= 1e3:
        raise InvalidArgumentError("sigma", f"must be in [1e-3, 1e3] px, got {s!r}")
    n = 2 * math.ceil(3.0 * s) + 1 if size is None else size
    if isinstance(n, int | np.integer) and not isinstance(n, bool) and n > 6001:
        raise InvalidArgumentError("size", f"too large: must be <= 6001, got {n}")
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1 or n % 2 == 0:
        raise InvalidArgumentError("size", f"must be a positive odd integer, got {size!r}")
    r = int(n) // 2
    x = np.arange(-r, r + 1, dtype=np.float64)
    xx, yy = np.meshgrid(x, x)
    g = np.exp(-(xx**2 + yy**2) / (2.0 * s * s)) / (2.0 * math.pi * s * s)
    return g / g.sum() if normalize else g


def gaussian_smooth(image: ArrayLike, sigma: float, size: int | None = None) -> NDArray[np.float64]:
    """Smoothing of 4.1.1: eq 4.1 with the normalized kernel of eq 4.3."""
    return spatial_operation(image, gaussian_kernel(sigma, size))
