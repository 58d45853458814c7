"""Tests of agvloc.reference.rssi (thesis 5.1, eqs 5.1-5.5).

Independent sources:
- ns-3's own propagation-loss test suite
  (``src/propagation/test/propagation-loss-model-test-suite.cc``): received
  power of its Friis model (lambda = 0.125 m, Pt = 0.05035702 W, unit gains)
  at 100-2000 m, and of its log-distance model (reference loss 40.045997 dB at
  1 m, exponent 3) at 10-80 m, published to 6 significant digits;
- the thesis's Table 7.5 ("50 [dBm] = 100 [W]") and its Listing B.2, whose
  distance formula is re-typed here literally;
- hand-worked numbers for the thesis radio.
"""

from __future__ import annotations

import inspect
import math
from typing import Any

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from agvloc.fixtures.thesis import radio_spec
from agvloc.reference.errors import InvalidArgumentError, NonFiniteError, ShapeError
from agvloc.reference.rssi import (
    CUTOFF_MOVING_DBM,
    CUTOFF_STATIONARY_DBM,
    SPEED_OF_LIGHT,
    THESIS_SHADOWING_SIGMA_DB,
    RadioSpec,
    dbi_to_gain,
    dbm_to_watts,
    distance_from_rssi,
    draw_shadowing,
    friis_received_power_ratio,
    gain_to_dbi,
    log_distance_received_power_ratio,
    ranges_from_rssi,
    received_power_dbm,
    thesis_radio,
    usable_transmitters,
    watts_to_dbm,
    wavelength,
)

# ns-3 propagation-loss-model-test-suite.cc
NS3_LAMBDA = 0.125
NS3_PT_W = 0.05035702
NS3_FRIIS = [
    (100.0, 4.98265e-10),
    (500.0, 1.99306e-11),
    (1000.0, 4.98265e-12),
    (2000.0, 1.24566e-12),
]
NS3_LOGDIST_REFERENCE_LOSS_DB = 40.045997
NS3_LOGDIST_EXPONENT = 3.0
NS3_LOGDIST = [(10.0, 4.98265e-9), (20.0, 6.22831e-10), (40.0, 7.78539e-11), (80.0, 9.73173e-12)]
# 6 significant digits: half a unit in the last place is at most 5e-6 relative
NS3_RTOL = 5e-6


def ns3_radio() -> RadioSpec:
    return RadioSpec(
        frequency=SPEED_OF_LIGHT / NS3_LAMBDA,
        tx_power_dbm=10.0 * math.log10(NS3_PT_W) + 30.0,
        tx_gain_dbi=0.0,
        rx_gain_dbi=0.0,
    )


# --------------------------------------------------------------------------
# against ns-3


@pytest.mark.parametrize(("distance", "expected_w"), NS3_FRIIS)
def test_friis_matches_ns3(distance: float, expected_w: float) -> None:
    ratio = friis_received_power_ratio(distance, SPEED_OF_LIGHT / NS3_LAMBDA)
    assert ratio * NS3_PT_W == pytest.approx(expected_w, rel=NS3_RTOL, abs=0.0)


@pytest.mark.parametrize(("distance", "expected_w"), NS3_LOGDIST)
def test_log_distance_matches_ns3(distance: float, expected_w: float) -> None:
    ratio = log_distance_received_power_ratio(
        distance, SPEED_OF_LIGHT / NS3_LAMBDA, NS3_LOGDIST_EXPONENT
    )
    assert ratio * NS3_PT_W == pytest.approx(expected_w, rel=NS3_RTOL, abs=0.0)
    rssi = received_power_dbm(distance, ns3_radio(), NS3_LOGDIST_EXPONENT)
    assert dbm_to_watts(rssi) == pytest.approx(expected_w, rel=NS3_RTOL, abs=0.0)


def test_ns3_reference_loss_is_friis_at_one_metre() -> None:
    # ns-3's log-distance ReferenceLoss is the Friis loss at its 1 m reference
    radio = ns3_radio()
    loss = radio.tx_power_dbm - radio.reference_power_dbm
    assert loss == pytest.approx(NS3_LOGDIST_REFERENCE_LOSS_DB, abs=5e-6)


# --------------------------------------------------------------------------
# the thesis's numbers


def test_table_7_5_power_conversion() -> None:
    # Table 7.5: "50 [dBm] = 100 [W]" (eq 5.3 as printed would give 20 dBW)
    assert watts_to_dbm(100.0) == pytest.approx(50.0, abs=1e-12)
    assert dbm_to_watts(50.0) == pytest.approx(100.0, rel=1e-12)
    assert watts_to_dbm(1e-3) == pytest.approx(0.0, abs=1e-12)


def test_thesis_radio_matches_the_transcribed_table() -> None:
    # two independent transcriptions of Table 7.5 must agree
    spec = radio_spec()
    radio = thesis_radio()
    assert radio.frequency == spec.frequency_hz
    assert radio.tx_power_dbm == spec.tx_power_dbm
    assert radio.tx_gain_dbi == spec.tx_gain_db
    assert radio.rx_gain_dbi == spec.rx_gain_db
    assert watts_to_dbm(spec.tx_power_w) == pytest.approx(radio.tx_power_dbm)
    assert spec.shadowing_std_db == THESIS_SHADOWING_SIGMA_DB


def test_thesis_radio_carries_no_exponent() -> None:
    fields = {f for f in thesis_radio().__dataclass_fields__}
    assert not any("exponent" in f for f in fields)
    assert radio_spec().path_loss_exponent is None
    # every function that needs the exponent requires it
    for fn in (received_power_dbm, distance_from_rssi, ranges_from_rssi):
        param = inspect.signature(fn).parameters["exponent"]
        assert param.default is inspect.Parameter.empty


def test_thesis_radio_hand_worked() -> None:
    # lambda = 299792458 / 2.442e9 = 0.1227651 m
    assert wavelength(2442e6) == pytest.approx(0.12276513, rel=1e-7)
    # 50 + 2.5 + 2.5 + 20 log10(0.12276513) - 20 log10(4 pi)
    #   = 55 - 18.218499 - 21.984197 = 14.797304 dBm at 1 m
    assert thesis_radio().reference_power_dbm == pytest.approx(14.797304, abs=2e-6)
    # a = 2 at 10 m: 20 dB below; a = 4 at 10 m: 40 dB below
    assert received_power_dbm(10.0, thesis_radio(), 2.0) == pytest.approx(-5.202696, abs=2e-6)
    assert received_power_dbm(10.0, thesis_radio(), 4.0) == pytest.approx(-25.202696, abs=2e-6)


def listing_b2_distance(rssi: float, attenuation: float) -> float:
    """Listing B.2, lines 22-23, re-typed with the Table 7.5 values."""
    tx_pow, tx_gain, rx_gain = 50.0, 2.5, 2.5
    wave = 299792458.0 / 2442e6
    return math.pow(
        10,
        (rssi - tx_pow - tx_gain - rx_gain - 20 * math.log10(wave) + 20 * math.log10(4 * math.pi))
        / (-10 * attenuation),
    )


def listing_b2_rssi(d: float, noise: float, attenuation: float) -> float:
    """Listing B.2, lines 58-59."""
    tx_pow, tx_gain, rx_gain = 50.0, 2.5, 2.5
    wave = 299792458.0 / 2442e6
    return (
        tx_pow
        + tx_gain
        + rx_gain
        - noise
        + 20 * math.log10(wave)
        - 20 * math.log10(4 * math.pi)
        - 10 * attenuation * math.log10(d)
    )


@pytest.mark.parametrize("a", [2.0, 3.0, 4.5, 6.0])
@pytest.mark.parametrize("d", [2.0, 13.7, 60.0, 250.0])
def test_agrees_with_listing_b2(a: float, d: float) -> None:
    radio = thesis_radio()
    assert received_power_dbm(d, radio, a, shadowing_db=1.7) == pytest.approx(
        listing_b2_rssi(d, 1.7, a), abs=1e-10
    )
    rssi = listing_b2_rssi(d, 0.0, a)
    assert distance_from_rssi(rssi, radio, a) == pytest.approx(
        listing_b2_distance(rssi, a), rel=1e-12
    )


# --------------------------------------------------------------------------
# consistency between the equations


@given(d=st.floats(0.01, 1e5), f=st.floats(1e8, 1e11), gt=st.floats(0.1, 10), gr=st.floats(0.1, 10))
@settings(max_examples=60, deadline=None)
def test_log_distance_with_exponent_two_is_friis(d: float, f: float, gt: float, gr: float) -> None:
    assert log_distance_received_power_ratio(d, f, 2.0, gt, gr) == pytest.approx(
        friis_received_power_ratio(d, f, gt, gr), rel=1e-12
    )


@given(
    d=st.floats(1.0, 1e4),
    a=st.floats(1.5, 6.0),
    pt=st.floats(-10, 60),
    gt=st.floats(-5, 15),
    gr=st.floats(-5, 15),
)
@settings(max_examples=60, deadline=None)
def test_eq_5_4_is_eq_5_2_in_decibels(d: float, a: float, pt: float, gt: float, gr: float) -> None:
    radio = RadioSpec(2442e6, pt, gt, gr)
    linear = dbm_to_watts(pt) * log_distance_received_power_ratio(
        d, radio.frequency, a, dbi_to_gain(gt), dbi_to_gain(gr)
    )
    assert received_power_dbm(d, radio, a) == pytest.approx(watts_to_dbm(linear), abs=1e-9)


@given(d=st.floats(1.0, 1e5), a=st.floats(1.5, 6.0))
@settings(max_examples=80, deadline=None)
def test_distance_from_rssi_inverts_rssi_at_distance(d: float, a: float) -> None:
    radio = thesis_radio()
    assert distance_from_rssi(received_power_dbm(d, radio, a), radio, a) == pytest.approx(
        d, rel=1e-12
    )


def test_slope_is_ten_a_db_per_decade() -> None:
    radio = thesis_radio()
    for a in (2.0, 3.5, 6.0):
        drop = received_power_dbm(10.0, radio, a) - received_power_dbm(100.0, radio, a)
        assert drop == pytest.approx(10.0 * a, abs=1e-12)


def test_shadowing_weakens_the_link() -> None:
    radio = thesis_radio()
    base = received_power_dbm([5.0, 50.0], radio, 3.0)
    shadowed = received_power_dbm([5.0, 50.0], radio, 3.0, shadowing_db=[2.0, -1.0])
    np.testing.assert_allclose(shadowed, base - np.array([2.0, -1.0]), atol=1e-12)


def test_vectorized_over_links() -> None:
    d = np.array([[1.0, 10.0, 100.0], [2.0, 20.0, 200.0]])
    out = received_power_dbm(d, thesis_radio(), 2.0)
    assert out.shape == (2, 3)
    for idx in np.ndindex(d.shape):
        assert out[idx] == pytest.approx(received_power_dbm(float(d[idx]), thesis_radio(), 2.0))


@given(x=st.floats(-150, 80))
@settings(max_examples=40, deadline=None)
def test_decibel_round_trips(x: float) -> None:
    assert watts_to_dbm(dbm_to_watts(x)) == pytest.approx(x, abs=1e-9)
    assert gain_to_dbi(dbi_to_gain(x / 4)) == pytest.approx(x / 4, abs=1e-9)


# --------------------------------------------------------------------------
# shadowing draws


def test_shadowing_mode_has_no_default() -> None:
    assert inspect.signature(draw_shadowing).parameters["mode"].default is inspect.Parameter.empty
    with pytest.raises(InvalidArgumentError) as err:
        draw_shadowing((3, 4), 6.0, 0, "per_beacon")  # type: ignore[arg-type]
    assert err.value.argument == "mode"


def test_per_link_shadowing_statistics() -> None:
    x = draw_shadowing((20000, 8), 6.0, 1, "per_link")
    assert x.shape == (20000, 8)
    # std within 3% (n = 160000: standard error of the std is 0.18%)
    assert np.std(x) == pytest.approx(6.0, rel=0.03)
    corr = np.corrcoef(x, rowvar=False)
    assert np.max(np.abs(corr - np.eye(8))) < 0.05


def test_per_epoch_shadowing_is_shared_by_every_link() -> None:
    x = draw_shadowing((5000, 14), 6.0, 2, "per_epoch")
    assert x.shape == (5000, 14)
    np.testing.assert_array_equal(x, np.repeat(x[:, :1], 14, axis=1))
    assert np.std(x[:, 0]) == pytest.approx(6.0, rel=0.05)


def test_shadowing_is_reproducible_from_the_seed() -> None:
    a = draw_shadowing((4, 3), 6.0, 42, "per_link")
    b = draw_shadowing((4, 3), 6.0, np.random.default_rng(42), "per_link")
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, draw_shadowing((4, 3), 6.0, 43, "per_link"))


def test_zero_sigma_means_no_shadowing() -> None:
    np.testing.assert_array_equal(draw_shadowing((3, 2), 0.0, 0, "per_link"), np.zeros((3, 2)))


# --------------------------------------------------------------------------
# cut-off


def test_cutoff_is_strict_and_thesis_values() -> None:
    assert CUTOFF_STATIONARY_DBM == -85.0
    assert CUTOFF_MOVING_DBM == (-80.0, -75.0)
    mask = usable_transmitters([-70.0, -75.0, -75.0001, -90.0], -75.0)
    np.testing.assert_array_equal(mask, [True, False, False, False])


def test_ranges_from_rssi_flags_above_reference() -> None:
    radio = thesis_radio()
    p0 = radio.reference_power_dbm
    rssi = np.array([[p0 + 2.0, -40.0, -90.0]])
    use = ranges_from_rssi(rssi, radio, 3.0, -85.0, above_reference="use")
    excl = ranges_from_rssi(rssi, radio, 3.0, -85.0, above_reference="exclude")
    np.testing.assert_array_equal(use.above_reference, [[True, False, False]])
    np.testing.assert_array_equal(use.usable, [[True, True, False]])
    np.testing.assert_array_equal(excl.usable, [[False, True, False]])
    assert use.ranges[0, 0] < 1.0
    assert use.ranges[0, 1] == pytest.approx(distance_from_rssi(-40.0, radio, 3.0))


# --------------------------------------------------------------------------
# bad input


@pytest.mark.parametrize(
    ("call", "argument"),
    [
        (lambda: wavelength(0.0), "frequency"),
        (lambda: wavelength(-2.4e9), "frequency"),
        (lambda: friis_received_power_ratio(0.0, 2.4e9), "distance"),
        (lambda: friis_received_power_ratio([1.0, -1.0], 2.4e9), "distance"),
        (lambda: friis_received_power_ratio(1.0, 2.4e9, gain_tx=0.0), "gain_tx"),
        (lambda: log_distance_received_power_ratio(1.0, 2.4e9, 0.0), "exponent"),
        (lambda: received_power_dbm(5.0, thesis_radio(), -2.0), "exponent"),
        (lambda: received_power_dbm(0.0, thesis_radio(), 2.0), "distance"),
        (lambda: distance_from_rssi(-60.0, thesis_radio(), 0.0), "exponent"),
        (lambda: distance_from_rssi(20.0, thesis_radio(), 2.0), "rssi_dbm"),
        (lambda: watts_to_dbm(0.0), "power"),
        (lambda: gain_to_dbi(-1.0), "gain"),
        (lambda: RadioSpec(0.0, 50.0, 2.5, 2.5), "frequency"),
        (lambda: draw_shadowing((2, 2), -1.0, 0, "per_link"), "sigma_db"),
        (lambda: draw_shadowing((), 1.0, 0, "per_link"), "shape"),
    ],
)
def test_bad_input_names_the_argument(call: object, argument: str) -> None:
    with pytest.raises(InvalidArgumentError) as err:
        call()  # type: ignore[operator]
    assert err.value.argument == argument


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_non_finite_rssi_is_rejected(bad: float) -> None:
    with pytest.raises(NonFiniteError) as err:
        distance_from_rssi([-60.0, bad], thesis_radio(), 2.0)
    assert err.value.argument == "rssi_dbm"
    with pytest.raises(NonFiniteError):
        usable_transmitters([bad], -85.0)


def test_rssi_above_reference_is_reported_not_turned_into_a_distance() -> None:
    radio = thesis_radio()
    with pytest.raises(InvalidArgumentError, match="reference distance"):
        distance_from_rssi(radio.reference_power_dbm + 0.5, radio, 2.0)
    # explicitly allowed, the formula gives the sub-metre value, never <= 0
    d = distance_from_rssi(radio.reference_power_dbm + 20.0, radio, 2.0, allow_above_reference=True)
    assert d == pytest.approx(0.1)


def test_mismatched_shadowing_shape() -> None:
    with pytest.raises(ShapeError) as err:
        received_power_dbm(np.ones(3), thesis_radio(), 2.0, shadowing_db=np.ones(4))
    assert err.value.argument == "shadowing_db"


_values = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True),
    st.lists(st.floats(allow_nan=True, allow_infinity=True), max_size=4),
    st.lists(st.lists(st.floats(-1e3, 1e3), min_size=2, max_size=2), max_size=3),
    st.integers(-3, 5),
    st.tuples(st.integers(-2, 4), st.integers(-2, 4)),
    st.just("x"),
    st.none(),
)


@given(a=_values, b=_values, c=_values)
@settings(max_examples=200, deadline=None)
def test_fuzz_raises_only_typed_errors(a: Any, b: Any, c: Any) -> None:
    from agvloc.reference.errors import LocalizationError

    radio = thesis_radio()
    for call in (
        lambda: wavelength(a),
        lambda: watts_to_dbm(a),
        lambda: dbm_to_watts(a),
        lambda: gain_to_dbi(a),
        lambda: dbi_to_gain(a),
        lambda: friis_received_power_ratio(a, b, c),
        lambda: log_distance_received_power_ratio(a, 2.4e9, b, c),
        lambda: received_power_dbm(a, radio, b, c),
        lambda: distance_from_rssi(a, radio, b),
        lambda: usable_transmitters(a, b),
        lambda: draw_shadowing(a, b, 0, "per_link"),
        lambda: draw_shadowing(a, 1.0, 0, c),
        lambda: ranges_from_rssi(a, radio, 3.0, b, above_reference="use"),
        lambda: RadioSpec(a, b, c, 0.0),
    ):
        try:
            call()
        except LocalizationError:
            pass
