"""Broken ``wifi_ekf`` implementations (RSSI links in the EKF; not in the thesis).

Each is one plain-numpy engine (``h``, ``H`` and the update written out again) with one
bug switched on, so the broken ``h`` is also the one its update uses; the reference is
called first only for its input checks.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from agvloc.conformance.broken import Broken, BrokenReference
from agvloc.reference import ekf
from agvloc.reference.frames import rpy_to_matrix


def _rotation(rpy: np.ndarray) -> np.ndarray:
    """Rz(yaw) Ry(pitch) Rx(roll), in arithmetic that also takes complex angles."""
    cr, sr, cp, sp = np.cos(rpy[0]), np.sin(rpy[0]), np.cos(rpy[1]), np.sin(rpy[1])
    cy, sy = np.cos(rpy[2]), np.sin(rpy[2])
    return np.array([
        [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
        [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
        [-sp, cp * sr, cp * cr],
    ])  # fmt: skip


def _p0(frequency: Any, tx_power_dbm: Any, tx_gain_dbi: Any, rx_gain_dbi: Any) -> float:
    lam = 299_792_458.0 / float(frequency)
    return (
        float(tx_power_dbm)
        + float(tx_gain_dbi)
        + float(rx_gain_dbi)
        + 20 * math.log10(lam)
        - 20 * math.log10(4 * math.pi)
    )


class _Engine(BrokenReference):
    """The wifi_ekf operations, textbook style, with the bug switches below."""

    claims = ("wifi_ekf",)
    log = staticmethod(np.log10)  # the logarithm of eq 5.4
    rotate_offset = True  # eq 5.21 corrected
    bias_sign = -1.0  # dh/db
    shift_on_dropout = False  # pair the j-th usable reading with transmitter j

    def _h_H(
        self, x: Any, transmitters: Any, radio: dict, exponent: Any, t_r_v: Any, links: Any
    ) -> tuple[np.ndarray, np.ndarray]:
        s = np.asarray(x, dtype=float)
        tx = np.asarray(transmitters, dtype=float)[[int(i) for i in links]]
        t = np.asarray(t_r_v, dtype=float)
        R = rpy_to_matrix(s[3:6]) if self.rotate_offset else np.eye(3)
        diff = s[0:3] + R @ t - tx
        d = np.linalg.norm(diff, axis=1)
        a = float(exponent)
        b = s[15] if s.shape[0] == 16 else 0.0
        h = _p0(**radio) - 10 * a * self.log(d) - b
        dlog = 1 / math.log(10) if self.log is np.log10 else 1.0
        g = diff / (d * d)[:, None]
        H = np.zeros((len(d), s.shape[0]))
        H[:, 0:3] = -10 * a * dlog * g
        if self.rotate_offset:
            for j in range(3):  # dR/dangle by complex step: exact to rounding
                e = np.zeros(3, dtype=complex)
                e[j] = 1e-30j
                dR = np.imag(_rotation(s[3:6] + e)) / 1e-30
                H[:, 3 + j] = -10 * a * dlog * (g @ (dR @ t))
        if s.shape[0] == 16:
            H[:, 15] = self.bias_sign
        return h, H

    @staticmethod
    def _radio(frequency: Any, tx_power_dbm: Any, tx_gain_dbi: Any, rx_gain_dbi: Any) -> dict:
        return {
            "frequency": frequency,
            "tx_power_dbm": tx_power_dbm,
            "tx_gain_dbi": tx_gain_dbi,
            "rx_gain_dbi": rx_gain_dbi,
        }

    def rssi_measurement(self, **args: Any) -> dict:
        self.reference("rssi_measurement", **args)
        h, _ = self._h_H(
            args["x"],
            args["transmitters"],
            self._radio(
                args["frequency"], args["tx_power_dbm"], args["tx_gain_dbi"], args["rx_gain_dbi"]
            ),
            args["exponent"],
            args["t_r_v"],
            args["links"],
        )
        return {"rssi_dbm": h}

    def rssi_measurement_jacobian(self, **args: Any) -> dict:
        self.reference("rssi_measurement_jacobian", **args)
        _, H = self._h_H(
            args["x"],
            args["transmitters"],
            self._radio(
                args["frequency"], args["tx_power_dbm"], args["tx_gain_dbi"], args["rx_gain_dbi"]
            ),
            args["exponent"],
            args["t_r_v"],
            args["links"],
        )
        return {"H": H}

    def wifi_ekf_update(self, **args: Any) -> dict:
        good = self.reference("wifi_ekf_update", **args)  # input checks
        x, P = np.asarray(args["x"], float), np.asarray(args["P"], float)
        r = np.asarray(args["rssi_dbm"], float)
        links = [i for i in range(len(r)) if np.isfinite(r[i]) and r[i] > args["cutoff_dbm"]]
        if not links:
            return good
        geometry = list(range(len(links))) if self.shift_on_dropout else links
        radio = self._radio(
            args["frequency"], args["tx_power_dbm"], args["tx_gain_dbi"], args["rx_gain_dbi"]
        )
        h, H = self._h_H(x, args["transmitters"], radio, args["exponent"], args["t_r_v"], geometry)
        Rm = float(args["link_sigma_db"]) ** 2 * np.eye(len(links))
        nu = r[links] - h
        S = H @ P @ H.T + Rm
        nis = float(nu @ np.linalg.solve(S, nu))
        out = {
            "x": x,
            "P": P,
            "links": links,
            "innovation": nu,
            "S": S,
            "nis": nis,
            "accepted": False,
        }
        if args["gate"] is not None and nis >= float(args["gate"]) ** 2:
            return out
        K = P @ H.T @ np.linalg.inv(S)
        xn = x + K @ nu
        xn[3:6] = ekf.wrap_angle(xn[3:6])
        A = np.eye(len(x)) - K @ H
        return {**out, "x": xn, "P": A @ P @ A.T + K @ Rm @ K.T, "accepted": True}


class NaturalLogInH(_Engine):
    """Eq 5.4 as the measurement function with ln(d) for log10(d) (and its derivative)."""

    log = staticmethod(np.log)


class OffsetNotRotated(_Engine):
    """Eq 5.21 as printed: the receiver at p + t_r_v whatever the vehicle's attitude."""

    rotate_offset = False


class BiasJacobianSignFlipped(_Engine):
    """dh/db = +1: the common-mode shadowing's column of H with the wrong sign."""

    bias_sign = 1.0


class LinkIndexShiftedOnDropout(_Engine):
    """The j-th usable reading paired with transmitter j: right until a link drops out."""

    shift_on_dropout = True


BROKEN = [
    Broken(
        "agvloc.conformance.broken.wifi:NaturalLogInH",
        "wifi_ekf",
        ("5.4", "6.3, 5.4"),
        "ln for log10 in eq 5.4 as the EKF's h(x)",
    ),
    Broken(
        "agvloc.conformance.broken.wifi:OffsetNotRotated",
        "wifi_ekf",
        ("5.21",),
        "receiver offset not turned with the vehicle (eq 5.21 as printed)",
    ),
    Broken(
        "agvloc.conformance.broken.wifi:BiasJacobianSignFlipped",
        "wifi_ekf",
        ("5.4, B.2",),
        "sign of dh/db flipped (common-mode shadowing)",
    ),
    Broken(
        "agvloc.conformance.broken.wifi:LinkIndexShiftedOnDropout",
        "wifi_ekf",
        ("5.2.1",),
        "a link's row moved onto another transmitter when one drops out",
    ),
]
