"""Outdoor runs: against a transcription of Listing B.2, noise-free exactness, failures, EKF."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from agvloc.reference.errors import InvalidArgumentError
from agvloc.simulation.chapter8.outdoor import (
    OutdoorParams,
    fit_path_loss_exponent,
    run_outdoor,
    wifi_fixes,
)
from agvloc.simulation.data.scenario import Scenario, load_scenarios


@pytest.fixture(scope="module")
def scen() -> dict[str, Scenario]:
    return load_scenarios()


def _listing_b2_fix(
    position: np.ndarray, beacons: np.ndarray, noise: float, a: float, cutoff: float
) -> np.ndarray | None:
    """Listing B.2 (findRssi + callback) transcribed line by line, numpy pinv included."""
    tx_pow, tx_gain, rx_gain = 50.0, 2.5, 2.5  # Table 7.5
    wave = 299_792_458.0 / 2442e6
    rssi, index = [], []
    for i in range(beacons.shape[0]):
        d = math.sqrt(sum((beacons[i, j] - position[j]) ** 2 for j in range(3)))
        r = (
            tx_pow
            + tx_gain
            + rx_gain
            - noise
            + 20 * math.log10(wave)
            - 20 * math.log10(4 * math.pi)
            - 10 * a * math.log10(d)
        )
        rssi.append(r)
        if r > cutoff:
            index.append(i)
    n = len(index)
    if n < 4:
        return None
    dist = [
        10
        ** (
            (
                rssi[index[i]]
                - tx_pow
                - tx_gain
                - rx_gain
                - 20 * math.log10(wave)
                + 20 * math.log10(4 * math.pi)
            )
            / (-10 * a)
        )
        for i in range(n)
    ]
    A = np.zeros((n - 1, 3))
    b = np.zeros(n - 1)
    for i in range(n - 1):
        A[i] = beacons[index[i + 1]] - beacons[index[0]]
        b[i] = 0.5 * (
            dist[0] ** 2
            - dist[i + 1] ** 2
            + float(np.sum((beacons[index[0]] - beacons[index[i + 1]]) ** 2))
        )
    x = np.linalg.pinv(A.T @ A) @ A.T @ b + beacons[index[0]]
    return x


@pytest.mark.parametrize("name", ["outdoor_stationary_4", "outdoor_moving_75"])
def test_lls_fixes_match_listing_b2(scen: dict[str, Scenario], name: str) -> None:
    sc = scen[name]
    assert sc.transmitters is not None and sc.rssi_cutoff_dbm is not None
    params = OutdoorParams(5.0)
    tr = sc.trajectory()
    rng = np.random.default_rng(7)
    noise = rng.normal(0.0, 6.0, size=len(tr))
    shadow = np.repeat(noise[None, :, None], sc.transmitters.shape[0], axis=2)
    fixes, status, _ = wifi_fixes(sc, tr, params, shadow, "lls")
    compared = 0
    for k in range(len(tr)):
        ref = _listing_b2_fix(tr.positions[k], sc.transmitters, noise[k], 5.0, sc.rssi_cutoff_dbm)
        if ref is None:
            assert status[0, k] != 0 and np.all(np.isnan(fixes[0, k]))
            continue
        # the listing's pseudo-inverse gives x, y of the planar solve and z = 5 (errata)
        np.testing.assert_allclose(fixes[0, k, :2], ref[:2], rtol=1e-9, atol=1e-7)
        assert ref[2] == pytest.approx(5.0)
        compared += 1
    assert compared > len(tr) // 2


def test_noise_free_fixes_are_exact(scen: dict[str, Scenario]) -> None:
    sc = scen["outdoor_moving_80"]
    params = OutdoorParams(4.0, shadowing_std_db=0.0, imu_noise_std=0.0)
    for est in ("lls", "ml"):
        run = run_outdoor(sc, params, [0], est)
        err = run.raw_error[np.isfinite(run.raw_error)]
        assert err.size > 0.9 * len(run.trajectory)
        assert float(err.max()) < 1e-6, est


def test_shared_shadowing_scales_every_range_alike(scen: dict[str, Scenario]) -> None:
    # Listing B.2: one draw per epoch -> every range times 10^(x / (10 a))
    sc = scen["outdoor_stationary_8"]
    from agvloc.reference import rssi

    tr = sc.trajectory(duration_s=1.0)
    assert sc.transmitters is not None
    a = 4.5
    shadow = rssi.draw_shadowing((1, len(tr), 8), 6.0, 3, "per_epoch")
    d = np.linalg.norm(tr.positions[:, None, :] - sc.transmitters[None], axis=-1)
    level = rssi.received_power_dbm(d[None], rssi.thesis_radio(), a, shadow)
    ranges = rssi.distance_from_rssi(level, rssi.thesis_radio(), a, allow_above_reference=True)
    ratio = ranges[0] / d
    np.testing.assert_allclose(ratio, ratio[:, :1] * np.ones((1, 8)), rtol=1e-12)
    np.testing.assert_allclose(ratio[:, 0], 10 ** (shadow[0, :, 0] / (10 * a)), rtol=1e-12)


def test_failures_are_counted_not_dropped(scen: dict[str, Scenario]) -> None:
    sc = replace(scen["outdoor_stationary_14"], rssi_cutoff_dbm=-20.0)  # nothing that weak
    run = run_outdoor(sc, OutdoorParams(5.0), [0, 1], "lls", duration_s=1.0)
    assert run.failures() == {"TOO_FEW_BEACONS": run.status.size}
    assert np.all(np.isnan(run.raw))
    assert np.all(np.isnan(run.ekf_xy))  # the filter never starts without a fix
    # 4 transmitters and the -85 dBm cut-off: some epochs hear only 3 (Table 8.5's run)
    run4 = run_outdoor(scen["outdoor_stationary_4"], OutdoorParams(5.9), [0], "lls")
    n_fail = int(np.sum(run4.heard < 4))
    assert n_fail > 0 and run4.failures()["TOO_FEW_BEACONS"] == n_fail


def test_ekf_tracks_the_s_path_without_noise(scen: dict[str, Scenario]) -> None:
    sc = scen["outdoor_moving_80"]
    params = OutdoorParams(
        4.0, shadowing_std_db=0.0, imu_noise_std=0.0, wifi_variance_m2=(1.0, 1.0)
    )
    run = run_outdoor(sc, params, [0], "lls")
    # exact fixes and IMU: what is left is the 15 Hz discretization of the turns (the
    # predict rotates the velocity with the yaw at the start of the step)
    assert float(np.nanmax(run.ekf_error)) < 0.25
    # the yaw lags at the yaw-rate steps where a turn begins or ends (the mechanism of the
    # thesis's orientation error rising in the turns, 8.2.2), and only there
    yaw_err = run.ekf_yaw_error[0]
    turning = np.abs(run.trajectory.angular_velocity[:, 2]) > 0
    assert float(np.nanmax(yaw_err)) < 0.02
    straight = ~np.convolve(turning, np.ones(61), "same").astype(bool)  # 2 s from any turn
    assert float(np.nanmax(yaw_err[straight & run.settled[0]])) < 1e-3
    # fusing the accelerometer raw (robot_localization) integrates v^2 kappa in the turns
    raw_acc = run_outdoor(sc, replace(params, compensate_centripetal=False), [0], "lls")
    assert float(np.nanmax(raw_acc.ekf_error)) > 1.5


def test_ekf_reduces_the_stationary_error(scen: dict[str, Scenario]) -> None:
    # the thesis's qualitative result (Tables 8.5-8.7): the EKF beats Wi-Fi alone
    run = run_outdoor(
        scen["outdoor_stationary_8"], OutdoorParams(5.9, (1.4, 12.0)), range(4), "lls"
    )
    assert np.nanmean(run.ekf_error) < 0.5 * np.nanmean(run.raw_error)


def test_ml_beats_lls_with_many_transmitters(scen: dict[str, Scenario]) -> None:
    sc = scen["outdoor_stationary_14"]
    params = OutdoorParams(5.9, shadowing="per_link")
    lls = run_outdoor(sc, params, range(4), "lls", ekf_enabled=False)
    ml = run_outdoor(sc, params, range(4), "ml", ekf_enabled=False)
    assert np.nanmean(ml.raw_error) < 0.8 * np.nanmean(lls.raw_error)


def test_same_seed_same_draws(scen: dict[str, Scenario]) -> None:
    sc = scen["outdoor_stationary_8"]
    a = run_outdoor(sc, OutdoorParams(5.0), [3], "lls", duration_s=2.0)
    b = run_outdoor(sc, OutdoorParams(5.0), [3], "lls", duration_s=2.0)
    c = run_outdoor(sc, OutdoorParams(5.0), [4], "lls", duration_s=2.0)
    np.testing.assert_array_equal(a.raw, b.raw)
    assert not np.allclose(a.raw, c.raw)


def test_fit_recovers_a_known_exponent(scen: dict[str, Scenario]) -> None:
    sc = scen["outdoor_stationary_8"]
    truth = run_outdoor(sc, OutdoorParams(4.25), range(3), "lls", ekf_enabled=False)
    target = float(np.nanmean(truth.raw_error))
    a, _, means = fit_path_loss_exponent(sc, target, range(3), np.arange(3.0, 5.51, 0.25).tolist())
    assert a == pytest.approx(4.25)
    assert np.all(np.diff(means) < 0)  # a larger exponent shrinks the range errors


def test_bad_input_names_the_argument(scen: dict[str, Scenario]) -> None:
    with pytest.raises(InvalidArgumentError) as e:
        OutdoorParams(0.5)
    assert e.value.argument == "path_loss_exponent"
    with pytest.raises(InvalidArgumentError) as e:
        run_outdoor(scen["indoor_moving"], OutdoorParams(4.0), [0])
    assert e.value.argument == "scenario"
    with pytest.raises(InvalidArgumentError) as e:
        run_outdoor(scen["outdoor_moving_80"], OutdoorParams(4.0), [])
    assert e.value.argument == "seeds"
    with pytest.raises(InvalidArgumentError) as e:
        run_outdoor(scen["outdoor_moving_80"], OutdoorParams(4.0), [0], "pinv")  # type: ignore[arg-type]
    assert e.value.argument == "estimator"
