"""The 15-state EKF over time, as robot_localization's ``ekf_localization_node`` runs it.

:class:`Filter` takes timestamped :class:`Measurement` s of any of the thesis's sensors
(marker poses, Wi-Fi positions, IMU rates and accelerations), predicts to each one's time
and fuses it with the equations of :mod:`agvloc.reference.ekf.filter` (computed for one filter
by :mod:`agvloc.reference.ekf.single`), and keeps the estimate history (:class:`EstimateRecord`).
State layout and conventions: :mod:`agvloc.reference.ekf.state`.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from typing import cast

import numpy as np
from numpy.typing import ArrayLike, NDArray

from agvloc.reference.ekf import single
from agvloc.reference.ekf.checks import (
    as_covariance,
    as_indices,
    as_q_convention,
    as_state,
    check_finite_psd,
)
from agvloc.reference.ekf.filter import (
    initialize_from_measurement,
    predict,
    two_d_pseudo_measurement,
)
from agvloc.reference.ekf.state import (
    MEASUREMENT_INDICES,
    MINIMUM_MEASUREMENT_VARIANCE,
    ORIENTATION,
    STATE_SIZE,
    QConvention,
)
from agvloc.reference.errors import InvalidArgumentError, NonFiniteError, ShapeError
from agvloc.reference.frames import wrap_angle
from agvloc.reference.validation import as_array, as_bool, as_positive, finite_result

__all__ = ["EstimateRecord", "Filter", "Measurement"]

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class Measurement:
    """One timestamped measurement of state entries, for :class:`Filter`.

    Attributes
    ----------
    time:
        Time stamp [s].
    z:
        Values (m,) of the state entries ``indices``, in SI units; NaN entries are dropped.
    R:
        Covariance (m, m), symmetric positive semi-definite.
    indices:
        The measured state indices (:data:`MEASUREMENT_INDICES` has the thesis's sensors).
    kind:
        A label kept in the estimate history (``"marker_pose"``, ``"wifi_position"``,
        ``"imu"`` or anything else).
    """

    time: float
    z: tuple[float, ...]
    R: tuple[tuple[float, ...], ...]
    indices: tuple[int, ...]
    kind: str = "custom"

    @classmethod
    def of_kind(cls, kind: str, time: float, z: ArrayLike, R: ArrayLike) -> Measurement:
        """A measurement of one of the thesis's sensors (:data:`MEASUREMENT_INDICES`).

        ``"marker_pose"``: z = (x, y, z, roll, pitch, yaw) from the markers (ch. 4);
        ``"wifi_position"``: z = (x, y, z) from trilateration (ch. 5);
        ``"imu"``: z = (vroll, vpitch, vyaw, ax, ay, az), body frame, gravity removed
        (:func:`agvloc.reference.imu.remove_gravity`).
        """
        if kind not in MEASUREMENT_INDICES:
            raise InvalidArgumentError(
                "kind", f"unknown measurement kind {kind!r}; known: {sorted(MEASUREMENT_INDICES)}"
            )
        return cls.create(time, z, R, MEASUREMENT_INDICES[kind], kind=kind)

    @classmethod
    def create(
        cls,
        time: float,
        z: ArrayLike,
        R: ArrayLike,
        indices: Sequence[int],
        *,
        kind: str = "custom",
    ) -> Measurement:
        """Validate and build a measurement (NaN allowed in ``z``; it is dropped later)."""
        return cls(time, z, R, indices, kind)  # type: ignore[arg-type]

    def __post_init__(self) -> None:
        # Validated however it is built (create, of_kind or the constructor itself).
        t = float(as_array(self.time, "time", ()))
        idx = as_indices(self.indices)
        zz = as_array(self.z, "z", (len(idx),), finite=False)
        if np.any(np.isinf(zz)):
            raise NonFiniteError("z", "contains infinity (NaN entries are dropped, inf is not)")
        RR = as_array(self.R, "R", (len(idx), len(idx)), finite=False)
        finite = np.isfinite(zz)
        # Only the rows/columns of finite entries are fused, so only they must be valid.
        check_finite_psd(RR[np.ix_(finite, finite)], "R")
        if not isinstance(self.kind, str):
            raise InvalidArgumentError("kind", f"expected a name, got {self.kind!r:.30}")
        object.__setattr__(self, "time", t)
        object.__setattr__(self, "z", tuple(float(v) for v in zz))
        object.__setattr__(self, "R", tuple(tuple(map(float, r)) for r in RR))
        object.__setattr__(self, "indices", idx)


@dataclass(frozen=True)
class EstimateRecord:
    """One entry of :attr:`Filter.history`: the estimate after a measurement.

    ``settled`` is false during the settling time after the first measurement (the thesis
    starts its statistics after the EKF's 2-3 s initialization, ch. 8.1.1).
    """

    time: float
    x: FloatArray
    P: FloatArray
    kind: str
    accepted: bool
    nis: float
    settled: bool


@dataclass
class Filter:
    """The 15-state EKF over time: feed timestamped measurements, read the estimate history.

    Each :meth:`process` predicts from the filter time to the measurement's time
    (:func:`~agvloc.reference.ekf.predict`) and fuses it (:func:`~agvloc.reference.ekf.update`),
    both by their one-filter path :mod:`agvloc.reference.ekf.single`, like robot_localization's
    ``ekf_localization_node`` without its history smoothing. Measurements may be of several
    kinds (:class:`Measurement`).

    Choices, all documented departures or thesis choices:

    - **Time order.** A measurement older than the filter time by more than
      ``time_tolerance`` raises :class:`~agvloc.reference.errors.InvalidArgumentError` naming
      ``measurement.time``; one older by at most the tolerance is fused at the filter time
      (``dt = 0``).
    - **NaN entries** of ``z`` are dropped per entry (robot_localization); a measurement
      with no finite entry is recorded as not accepted.
    - **Variance floor.** Measurement variances below
      :data:`MINIMUM_MEASUREMENT_VARIANCE` are raised to it (robot_localization).
    - **Initialization.** With ``initialize_from_first_measurement`` the first measurement
      is copied into the state and covariance (:func:`initialize_from_measurement`) as
      robot_localization does, instead of being fused into ``x0, P0``. The thesis's
      "initialization time of about 2-3 s" (ch. 8.1.1) is ``settling_time``: estimates
      within it are flagged ``settled=False`` in the history and left out of
      :meth:`settled_history`.
    - **2D mode** (``two_d_mode``): every measurement is fused together with
      :func:`two_d_pseudo_measurement` (z, roll, pitch, vz, vroll, vpitch, az = 0 with
      variance 1e-6), replacing any of those entries the measurement itself carries.
    """

    x0: ArrayLike
    P0: ArrayLike
    Q: ArrayLike
    q_convention: QConvention
    t0: float | None = None
    two_d_mode: bool = False
    initialize_from_first_measurement: bool = False
    gate: float | None = None
    settling_time: float = 0.0
    time_tolerance: float = 0.0
    x: FloatArray = field(init=False)
    P: FloatArray = field(init=False)
    time: float | None = field(init=False)
    history: list[EstimateRecord] = field(init=False, default_factory=list)
    _first_time: float | None = field(init=False, default=None)
    _initialized: bool = field(init=False, default=True)

    def __post_init__(self) -> None:
        self.x = as_state(self.x0, "x0")
        if self.x.shape != (STATE_SIZE,):
            raise ShapeError("x0", f"expected shape (15,), got {self.x.shape}")
        self.x = self.x.copy()
        self.x[ORIENTATION] = wrap_angle(self.x[ORIENTATION])
        self.P = as_covariance(self.P0, "P0", STATE_SIZE)
        if self.P.shape != (STATE_SIZE, STATE_SIZE):
            raise ShapeError("P0", f"expected shape (15, 15), got {self.P.shape}")
        self.Q = as_covariance(self.Q, "Q", STATE_SIZE)
        if np.shape(self.Q) != (STATE_SIZE, STATE_SIZE):
            raise ShapeError("Q", f"expected shape (15, 15), got {np.shape(self.Q)}")
        self.q_convention = as_q_convention(self.q_convention)  # type: ignore[assignment]
        # Real bools only: the string "False" is truthy and would turn the mode on.
        self.two_d_mode = as_bool(self.two_d_mode, "two_d_mode")
        self.initialize_from_first_measurement = as_bool(
            self.initialize_from_first_measurement, "initialize_from_first_measurement"
        )
        if self.gate is not None:
            self.gate = as_positive(self.gate, "gate")
        self.settling_time = as_positive(self.settling_time, "settling_time", allow_zero=True)
        self.time_tolerance = as_positive(self.time_tolerance, "time_tolerance", allow_zero=True)
        self.time = None if self.t0 is None else float(as_array(self.t0, "t0", ()))
        self._initialized = not self.initialize_from_first_measurement

    def _prepare(self, m: Measurement) -> tuple[FloatArray, FloatArray, tuple[int, ...]]:
        z = np.asarray(m.z, dtype=np.float64)
        R = np.asarray(m.R, dtype=np.float64)
        keep = np.isfinite(z)
        z, R = z[keep], R[np.ix_(keep, keep)]
        idx = tuple(i for i, k in zip(m.indices, keep, strict=True) if k)
        if idx:
            d = np.arange(len(idx))
            R = R.copy()
            R[d, d] = np.maximum(R[d, d], MINIMUM_MEASUREMENT_VARIANCE)
        if self.two_d_mode:
            z2, R2, idx2 = two_d_pseudo_measurement()
            own = [j for j, i in enumerate(idx) if i not in idx2]
            z = np.concatenate([z[own], z2])
            R = np.block(
                [
                    [R[np.ix_(own, own)], np.zeros((len(own), len(idx2)))],
                    [np.zeros((len(idx2), len(own))), R2],
                ]
            )
            idx = tuple(idx[j] for j in own) + idx2
        return z, R, idx

    def process(self, measurement: Measurement) -> EstimateRecord:
        """Predict to ``measurement.time``, fuse the measurement, append and return the record.

        Raises
        ------
        InvalidArgumentError
            ``measurement.time`` is older than the filter time by more than
            ``time_tolerance`` (out of order), or ``measurement`` is not a
            :class:`Measurement`.
        """
        if not isinstance(measurement, Measurement):
            raise InvalidArgumentError(
                "measurement", f"expected a Measurement, got {type(measurement).__name__}"
            )
        t = measurement.time
        if self.time is None:
            self.time = t
        dt = t - self.time
        if dt < 0:
            if -dt > self.time_tolerance:
                raise InvalidArgumentError(
                    "measurement.time",
                    f"out of order: {t!r} s is {-dt:.6g} s older than the filter time "
                    f"{self.time!r} s (tolerance {self.time_tolerance:g} s)",
                )
            dt = 0.0  # within tolerance: fused at the filter time
        if self._first_time is None:
            self._first_time = t
        z, R, idx = self._prepare(measurement)
        before = self.x, self.P, self.time
        accepted, nis = False, float("nan")
        if idx and not self._initialized:
            self.x, self.P = initialize_from_measurement(self.x, self.P, z, R, idx)
            self._initialized = True
            self.time = max(self.time, t)
            accepted, nis = True, 0.0
        else:
            if dt > 0:
                Q = cast(FloatArray, self.Q)  # an array since __post_init__
                per_step = self.q_convention == "per_step"
                self.x, self.P = single.predict_one(self.x, self.P, dt, Q, per_step=per_step)
                self.time = t
            if idx:
                self.x, self.P, _, _, nis, accepted = single.update_one(
                    self.x, self.P, z, R, idx, self.gate
                )
        # The steps ran unvalidated (the filter's own state is known valid): check that
        # extreme but finite measurements did not overflow it.
        if not (np.isfinite(self.x).all() and np.isfinite(self.P).all()):
            self.x, self.P, self.time = before
            finite_result(np.array(np.nan), "measurement", "the filter state")
        record = EstimateRecord(
            time=self.time,
            x=self.x.copy(),
            P=self.P.copy(),
            kind=measurement.kind,
            accepted=accepted,
            nis=nis,
            settled=self.time - self._first_time >= self.settling_time,
        )
        self.history.append(record)
        return record

    def run(self, measurements: Iterable[Measurement]) -> list[EstimateRecord]:
        """Process a stream of measurements in order; return the records it added."""
        return [self.process(m) for m in measurements]

    def history_arrays(
        self, *, settled_only: bool = False
    ) -> tuple[FloatArray, FloatArray, FloatArray]:
        """The history as arrays: times (K,), states (K, 15), covariances (K, 15, 15)."""
        records = self.settled_history() if settled_only else self.history
        if not records:
            return np.zeros(0), np.zeros((0, STATE_SIZE)), np.zeros((0, STATE_SIZE, STATE_SIZE))
        return (
            np.array([r.time for r in records]),
            np.stack([r.x for r in records]),
            np.stack([r.P for r in records]),
        )

    def settled_history(self) -> list[EstimateRecord]:
        """The records after the settling time (what the thesis's statistics use)."""
        return [r for r in self.history if r.settled]

    def predict_to(self, time: float) -> tuple[FloatArray, FloatArray]:
        """The prediction at ``time`` (>= filter time) without changing the filter."""
        if self.time is None:
            return self.x.copy(), self.P.copy()
        dt = float(as_array(time, "time", ())) - self.time
        if dt < 0:
            raise InvalidArgumentError("time", f"{time!r} s is before the filter time")
        try:
            return predict(self.x, self.P, dt, self.Q, q_convention=self.q_convention)
        except NonFiniteError:  # the filter's own state is finite: the step is too long
            raise NonFiniteError("time", "value too large: the prediction overflows") from None
