"""Properties of the ``frames`` capability (thesis 4.1.3, Listing B.1), checked against scipy.

Rotations and conversions are compared with ``scipy.spatial.transform``; the
frame chain of eqs 4.4-4.10 is compared with the composition of 4x4 homogeneous
matrices (``numpy.linalg``), computed here independently of the implementation.
"""

from __future__ import annotations

import warnings

import numpy as np
from hypothesis import given
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from agvloc.conformance import strategies as sl
from agvloc.conformance.invoke import call_ok, invoke
from agvloc.conformance.marks import expect, property_case

CAP = "frames"


def _h(R, t):
    m = np.eye(4)
    m[:3, :3], m[:3, 3] = R, t
    return m


def _close(a, b, atol=1e-9):
    return np.allclose(np.asarray(a, dtype=float), np.asarray(b, dtype=float), atol=atol, rtol=0)


@property_case(CAP, "Listing B.1", "quaternion_to_matrix_matches_scipy")
@given(q=sl.quaternions(unit=False))
def test_quaternion_to_matrix(impl, q):
    R = call_ok(impl, "quaternion_to_matrix", {"q": q})["R"]
    want = Rotation.from_quat(q).as_matrix()
    expect(
        _close(R, want),
        "Listing B.1",
        f"matrix of q = {q.tolist()} differs from scipy's: {np.asarray(R).tolist()}",
    )


@property_case(CAP, "Listing B.1", "matrix_to_quaternion_matches_scipy")
@given(R=sl.rotations())
def test_matrix_to_quaternion(impl, R):
    q = np.asarray(call_ok(impl, "matrix_to_quaternion", {"R": R})["q"], dtype=float)
    want = Rotation.from_matrix(R).as_quat()
    ok = _close(q, want, 1e-8) or _close(q, -want, 1e-8)
    expect(
        ok,
        "Listing B.1",
        f"quaternion of a rotation by {np.degrees(Rotation.from_matrix(R).magnitude()):.6f} "
        f"deg is {q.tolist()}, scipy says +-{want.tolist()}",
    )


@property_case(CAP, "Listing B.1", "half_turn_round_trip")
@given(R=sl.half_turns())
def test_half_turn_round_trip(impl, R):
    """Near 180 degrees w ~ 0: Listing B.1's division by 4w fails here."""
    q = call_ok(impl, "matrix_to_quaternion", {"R": R})["q"]
    back = call_ok(impl, "quaternion_to_matrix", {"q": q})["R"]
    expect(
        _close(back, R, 1e-8),
        "Listing B.1",
        f"matrix -> quaternion -> matrix does not return a half turn: {q}",
    )


@property_case(CAP, "ROS convention", "rpy_to_matrix_matches_scipy")
@given(rpy=sl.rpy_angles(0.0))
def test_rpy_to_matrix(impl, rpy):
    R = call_ok(impl, "rpy_to_matrix", {"rpy": rpy})["R"]
    want = Rotation.from_euler("xyz", rpy).as_matrix()
    expect(
        _close(R, want),
        "ROS convention",
        f"R(rpy={rpy.tolist()}) is not Rz(yaw) Ry(pitch) Rx(roll)",
    )


@property_case(CAP, "ROS convention", "matrix_to_rpy_inverts")
@given(R=sl.rotations())
def test_matrix_to_rpy(impl, R):
    rpy = np.asarray(call_ok(impl, "matrix_to_rpy", {"R": R})["rpy"], dtype=float)
    back = Rotation.from_euler("xyz", rpy).as_matrix()
    expect(
        _close(back, R, 1e-7), "ROS convention", f"rpy {rpy.tolist()} does not rebuild the rotation"
    )
    expect(
        bool(np.all(np.abs(rpy) <= np.pi + 1e-12)) and abs(rpy[1]) <= np.pi / 2 + 1e-12,
        "ROS convention",
        f"rpy {rpy.tolist()} outside roll, yaw in (-pi, pi], |pitch| <= pi/2",
    )


@property_case(CAP, "4.1.3", "compose_matches_matrices")
@given(a=sl.poses(), b=sl.poses())
def test_compose(impl, a, b):
    (R_a_b, t_a_b), (R_b_c, t_b_c) = a, b
    got = call_ok(impl, "compose", {"R_b_c": R_b_c, "t_b_c": t_b_c, "R_a_b": R_a_b, "t_a_b": t_a_b})
    want = _h(R_b_c, t_b_c) @ _h(R_a_b, t_a_b)
    expect(
        _close(got["R_a_c"], want[:3, :3]) and _close(got["t_a_c"], want[:3, 3], 1e-7),
        "4.1.3",
        "compose(b->c, a->b) is not the matrix product T_b_c T_a_b",
    )


@property_case(CAP, "4.4-4.5", "invert_matches_matrices")
@given(pose=sl.poses())
def test_invert(impl, pose):
    R, t = pose
    got = call_ok(impl, "invert", {"R_a_b": R, "t_a_b": t})
    want = np.linalg.inv(_h(R, t))
    expect(
        _close(got["R_b_a"], want[:3, :3]) and _close(got["t_b_a"], want[:3, 3], 1e-7),
        "4.4-4.5",
        f"inverse translation {got['t_b_a']} != -R^T t = {want[:3, 3].tolist()}",
    )


@property_case(CAP, "3.8", "apply_transform")
@given(pose=sl.poses(), points=sl.points_in_view())
def test_apply(impl, pose, points):
    R, t = pose
    got = call_ok(impl, "apply_transform", {"R_a_b": R, "t_a_b": t, "points_a": points})
    expect(_close(got["points_b"], points @ R.T + t, 1e-7), "3.8", "p_b != R p_a + t")


@property_case(CAP, "4.4-4.10", "chain_recovers_vehicle_pose")
@given(s=sl.marker_sightings())
def test_chain_recovers_truth(impl, s):
    got = call_ok(
        impl,
        "vehicle_pose_from_marker",
        {k: s[k] for k in ("R_t_c", "t_t_c", "R_c_v", "t_c_v", "R_t_w", "t_t_w")},
    )
    expect(
        _close(got["t_v_w"], s["t_v_w"], 1e-7),
        "4.4-4.10",
        f"vehicle position {got['t_v_w']} != truth {s['t_v_w'].tolist()}",
    )
    expect(_close(got["R_v_w"], s["R_v_w"], 1e-8), "4.8-4.10", "vehicle orientation != truth")


@property_case(CAP, "4.4-4.10", "chain_steps")
@given(s=sl.marker_sightings())
def test_chain_steps(impl, s):
    """Each step of the chain against homogeneous matrices (eqs 4.4-4.5, 4.6-4.8, 4.9-4.10)."""
    inv = np.linalg.inv
    m_v_c = inv(_h(s["R_c_v"], s["t_c_v"]))
    got = call_ok(impl, "vehicle_in_camera", {"R_c_v": s["R_c_v"], "t_c_v": s["t_c_v"]})
    expect(
        _close(got["R_v_c"], m_v_c[:3, :3]) and _close(got["t_v_c"], m_v_c[:3, 3], 1e-8),
        "4.4-4.5",
        f"t_v_c {got['t_v_c']} != -R_c_v^T t_c_v {m_v_c[:3, 3].tolist()}",
    )
    m_v_t = inv(_h(s["R_t_c"], s["t_t_c"])) @ m_v_c
    got = call_ok(
        impl,
        "vehicle_in_marker",
        {"R_t_c": s["R_t_c"], "t_t_c": s["t_t_c"], "R_v_c": m_v_c[:3, :3], "t_v_c": m_v_c[:3, 3]},
    )
    expect(
        _close(got["t_v_t"], m_v_t[:3, 3], 1e-7),
        "4.6-4.7",
        f"t_v_t {got['t_v_t']} != R_t_c^T (t_v_c - t_t_c) {m_v_t[:3, 3].tolist()}",
    )
    expect(_close(got["R_v_t"], m_v_t[:3, :3], 1e-8), "4.8", "R_v_t != R_t_c^T R_v_c")
    m_v_w = _h(s["R_t_w"], s["t_t_w"]) @ m_v_t
    got = call_ok(
        impl,
        "vehicle_in_world",
        {"R_t_w": s["R_t_w"], "t_t_w": s["t_t_w"], "R_v_t": m_v_t[:3, :3], "t_v_t": m_v_t[:3, 3]},
    )
    expect(
        _close(got["t_v_w"], m_v_w[:3, 3], 1e-7) and _close(got["R_v_w"], m_v_w[:3, :3]),
        "4.9-4.10",
        "vehicle pose in the world != T_t_w T_v_t",
    )


@property_case(CAP, "8.1 gates", "gates")
@given(s=sl.marker_sightings(), angle_gate=st.floats(0.05, 1.5), distance_gate=st.floats(1, 30))
def test_gates(impl, s, angle_gate, distance_gate):
    args = {k: s[k] for k in ("R_t_c", "t_t_c", "R_c_v", "t_c_v", "R_t_w", "t_t_w")}
    got = call_ok(
        impl,
        "gated_vehicle_pose",
        {**args, "max_planar_angle": angle_gate, "max_distance": distance_gate},
    )
    # The camera in the marker frame: its pitch there is the planar angle, its distance the norm.
    m_c_t = np.linalg.inv(_h(s["R_t_c"], s["t_t_c"]))
    with warnings.catch_warnings():  # gimbal lock: roll/yaw ambiguous, pitch is not
        warnings.simplefilter("ignore", UserWarning)
        pitch = Rotation.from_matrix(m_c_t[:3, :3]).as_euler("xyz")[1]
    angle, dist = abs(pitch), float(np.linalg.norm(m_c_t[:3, 3]))
    expect(
        abs(got["planar_angle"] - angle) < 1e-7 and abs(got["distance"] - dist) < 1e-7,
        "8.1 gates",
        f"planar angle / distance {got['planar_angle']}, {got['distance']} "
        f"!= |pitch of the camera in the marker frame| {angle}, |t_c_t| {dist}",
    )
    margin = 1e-6
    if abs(angle - angle_gate) < margin or abs(dist - distance_gate) < margin:
        return  # too close to a threshold to call
    should_accept = angle <= angle_gate and dist <= distance_gate
    expect(
        got["accepted"] == should_accept,
        "8.1 gates",
        f"accepted={got['accepted']} with planar angle {angle:.4f} (gate {angle_gate:.4f}) "
        f"and distance {dist:.3f} (gate {distance_gate:.3f})",
    )
    if should_accept:
        expect(_close(got["t_v_w"], s["t_v_w"], 1e-7), "4.4-4.10", "accepted pose != truth")
    else:
        want_gate = "planar_angle" if angle > angle_gate else "distance"
        expect(
            got["gate"] == want_gate,
            "8.1 gates",
            f"rejected by {got['gate']!r}, expected {want_gate!r}",
        )


@property_case(CAP, "Listing B.1", "non_rotations_rejected")
@given(
    R=sl.rotations(include_half_turns=False),
    kind=st.sampled_from(["scaled", "reflected", "sheared"]),
)
def test_non_rotations_rejected(impl, R, kind):
    if kind == "scaled":
        bad = R * 1.01
    elif kind == "reflected":
        bad = R @ np.diag([1.0, 1.0, -1.0])
    else:
        bad = R + np.array([[0, 0.05, 0], [0, 0, 0], [0, 0, 0]])
    outcome = invoke(impl, "matrix_to_quaternion", {"R": bad})
    expect(
        outcome.error is not None
        and outcome.error.kind == "invalid_argument"
        and outcome.error.argument == "R",
        "Listing B.1",
        f"a {kind} matrix must be rejected as invalid_argument naming 'R', got "
        f"{outcome.describe()}",
    )
