"""Validation of the thesis data in ``fixtures/thesis/`` and of its loaders.

Two kinds of checks:

* the raw JSON is read with :mod:`json` and numpy only (independent of
  ``agvloc.fixtures.thesis`` and ``reference``) and checked against facts of the thesis
  that do not come from the transcription itself: rotations are proper, the
  optical axes point where Section 7.3.2 says, std^2 matches the variance to
  printing precision, the percentages quoted in the text of Chapter 8 follow
  from the tables, Table 2.1 adds up, the scenario poses are those of eqs
  8.1-8.4 (typed again here, a second transcription);
* the loaders return what the files hold, read-only, and reject corrupted
  copies with a :class:`~agvloc.fixtures.thesis.FixtureFormatError` naming the field.
"""

from __future__ import annotations

import json
import math
import shutil
from collections import Counter
from decimal import Decimal
from pathlib import Path
from typing import Any

import numpy as np
import pytest

import agvloc.fixtures.thesis as thesis
from agvloc.fixtures.thesis import FixtureFormatError

DATA = Path(thesis.THESIS_ROOT)
FILES = sorted(DATA.glob("*.json"))


def raw(name: str) -> dict[str, Any]:
    data: dict[str, Any] = json.loads((DATA / f"{name}.json").read_text(encoding="utf-8"))
    return data


def assert_proper_rotation(matrix: Any, what: str) -> None:
    r = np.asarray(matrix, dtype=float)
    assert r.shape == (3, 3), what
    np.testing.assert_allclose(r.T @ r, np.eye(3), atol=1e-12, err_msg=f"{what}: not orthonormal")
    assert np.linalg.det(r) == pytest.approx(1.0, abs=1e-12), f"{what}: det != +1"


# ---------------------------------------------------------------------------
# Headers, provenance, flags
# ---------------------------------------------------------------------------


def test_every_document_is_present() -> None:
    names = {p.stem for p in FILES}
    assert names == {
        "cameras",
        "marker_map",
        "transmitters",
        "sensors",
        "scenarios",
        "results",
        "vehicle",
    }


@pytest.mark.parametrize("path", FILES, ids=lambda p: p.stem)
def test_header_has_schema_version_and_source(path: Path) -> None:
    data = json.loads(path.read_text(encoding="utf-8"))
    assert data["schema"] == f"agvloc.thesis.{path.stem}"
    assert data["version"] == 1
    src = data["source"]
    assert src["author"] == "Giacomazzo" and src["year"] == 2020
    assert "aluminum industry" in src["title"]
    assert src["sections"], "source must name the sections/tables used"


@pytest.mark.parametrize("path", FILES, ids=lambda p: p.stem)
def test_every_record_names_its_table_and_every_flag_is_explained(path: Path) -> None:
    data = json.loads(path.read_text(encoding="utf-8"))
    explained = set(data["flags"])
    used: set[str] = set()
    assert data["records"]
    for rec in data["records"]:
        assert isinstance(rec["table"], str) and rec["table"], rec
        used.update(rec["flags"])
        for field, field_flags in rec.get("field_flags", {}).items():
            assert set(field_flags) <= set(rec["flags"]), (rec["table"], field)
    assert used <= explained, f"flags used but not explained: {used - explained}"
    for flag, text in data["flags"].items():
        assert len(text) > 20, f"flag {flag} needs a real explanation"


# ---------------------------------------------------------------------------
# Rotations and frames (Tables 7.4, A.5, A.6)
# ---------------------------------------------------------------------------


def test_every_rotation_is_proper() -> None:
    rotations = [(f"tag {r['id']}", r["R_tag_world"]) for r in raw("marker_map")["records"]]
    rotations += [(f"camera {r['name']}", r["R_camera_vehicle"]) for r in raw("cameras")["records"]]
    rotations += [
        (f"sensor {r['kind']}", r["R_imu_vehicle"])
        for r in raw("sensors")["records"]
        if "R_imu_vehicle" in r
    ]
    assert len(rotations) == 29 + 3 + 1
    for what, matrix in rotations:
        assert_proper_rotation(matrix, what)


def test_table_7_4_optical_axes() -> None:
    # Section 7.3.2 / Figure 7.18: front camera looks forward, right camera to the
    # right (-y in REP-103), left camera to the left (+y).
    axes = {
        r["name"]: np.asarray(r["R_camera_vehicle"], float)[:, 2] for r in raw("cameras")["records"]
    }
    np.testing.assert_array_equal(axes["front"], [1, 0, 0])
    np.testing.assert_array_equal(axes["right"], [0, -1, 0])
    np.testing.assert_array_equal(axes["left"], [0, 1, 0])
    # Optical y points down (image rows grow downwards) for every camera.
    for r in raw("cameras")["records"]:
        np.testing.assert_array_equal(np.asarray(r["R_camera_vehicle"])[:, 1], [0, 0, -1])


def test_cameras_are_on_their_side_of_the_cabin() -> None:
    t = {r["name"]: np.asarray(r["T_camera_vehicle"], float) for r in raw("cameras")["records"]}
    assert t["right"][1] < 0 < t["left"][1]
    assert t["front"][0] > 0
    assert {v[2] for v in t.values()} == {2.8}


def test_markers_hang_on_vertical_walls() -> None:
    # Every tag normal (marker z) is horizontal: tags are on the potroom walls (7.2.1).
    for rec in raw("marker_map")["records"]:
        normal = np.asarray(rec["R_tag_world"], float)[:, 2]
        assert normal[2] == 0, rec["id"]


# ---------------------------------------------------------------------------
# The marker map's anomalies, exactly where docs/errata.md says
# ---------------------------------------------------------------------------


def _flagged(records: list[dict[str, Any]], flag: str) -> set[int]:
    return {r["id"] for r in records if flag in r["flags"]}


def test_marker_ids_unique_and_tag_19_missing() -> None:
    data = raw("marker_map")
    ids = [r["id"] for r in data["records"]]
    assert len(ids) == len(set(ids)) == 29  # Section 7.2.1: 29 tags
    assert set(ids) == set(range(30)) - {19}
    notes = " ".join(data["notes"])
    assert "no tag 19" in notes
    assert "id 30" in notes and 30 not in ids


def test_duplicate_poses_are_exactly_the_flagged_ones() -> None:
    recs = raw("marker_map")["records"]
    poses = Counter(json.dumps([r["R_tag_world"], r["T_tag_world"]]) for r in recs)
    duplicated = {
        r["id"] for r in recs if poses[json.dumps([r["R_tag_world"], r["T_tag_world"]])] > 1
    }
    assert duplicated == _flagged(recs, "duplicate_pose") == {15, 17}


def test_different_height_is_exactly_tag_18() -> None:
    recs = raw("marker_map")["records"]
    heights = Counter(r["T_tag_world"][2] for r in recs)
    usual = heights.most_common(1)[0][0]
    assert usual == 3.5
    odd = {r["id"] for r in recs if r["T_tag_world"][2] != usual}
    assert odd == _flagged(recs, "different_height") == {18}
    assert next(r for r in recs if r["id"] == 18)["T_tag_world"][2] == 4.5


def test_rotated_in_plane_flag_matches_the_matrices() -> None:
    recs = raw("marker_map")["records"]
    not_upright = {
        r["id"] for r in recs if not np.array_equal(np.asarray(r["R_tag_world"])[:, 1], [0, 0, 1])
    }
    assert not_upright == _flagged(recs, "rotated_in_plane") == {2, 5, 6, 7, 8, 10, 11, 12}


def test_marker_map_agrees_with_listing_b1_rotation_groups() -> None:
    # Listing B.1 lines 24-39: ids sharing a rotation variable share a matrix
    # (R_4 for 12 and R_5 for 11 are separate variables, so they are not tested
    # against each other).
    groups = [
        {0, 1, 3, 4, 9, 16, 23},
        {2, 8, 10},
        {29},
        {5, 6, 7},
        {12},
        {11},
        {13, 15, 17, 20, 21, 22, 24},
        {14, 18, 25, 26, 27, 28},
    ]
    by_id = {r["id"]: r["R_tag_world"] for r in raw("marker_map")["records"]}
    assert set().union(*groups) == set(by_id)
    for group in groups:
        assert len({json.dumps(by_id[i]) for i in group}) == 1, group


def test_numbers_kept_as_printed() -> None:
    by_id = {r["id"]: r for r in raw("marker_map")["records"]}
    assert by_id[0]["T_tag_world"] == [100.2, 25, 3.5]
    assert by_id[29]["T_tag_world"] == [105, 85.2, 3.5]
    assert raw("marker_map")["marker_size_m"] == 1


# ---------------------------------------------------------------------------
# Transmitters (Tables A.1-A.4)
# ---------------------------------------------------------------------------


def test_transmitter_ids_unique_per_layout_and_counts() -> None:
    recs = raw("transmitters")["records"]
    by_layout: dict[str, list[int]] = {}
    for r in recs:
        by_layout.setdefault(r["layout"], []).append(r["id"])
    assert {k: len(v) for k, v in by_layout.items()} == {
        "stationary_4": 4,
        "stationary_8": 8,
        "stationary_14": 14,
        "moving": 14,
    }
    for layout, ids in by_layout.items():
        assert ids == list(range(len(ids))), layout


def test_all_transmitters_at_5_m() -> None:
    # Sections 7.2.2 and 8.2.1: every antenna at 5 m height.
    z = {r["T_transmitter_world"][2] for r in raw("transmitters")["records"]}
    assert z == {5}


def test_duplicate_position_is_exactly_a4_0_and_7() -> None:
    recs = raw("transmitters")["records"]
    seen = Counter((r["layout"], tuple(r["T_transmitter_world"])) for r in recs)
    duplicated = {
        (r["layout"], r["id"])
        for r in recs
        if seen[(r["layout"], tuple(r["T_transmitter_world"]))] > 1
    }
    flagged = {(r["layout"], r["id"]) for r in recs if "duplicate_position" in r["flags"]}
    assert duplicated == flagged == {("moving", 0), ("moving", 7)}
    assert next(r for r in recs if r["layout"] == "moving" and r["id"] == 7)[
        "T_transmitter_world"
    ] == [-42, -90, 5]


def test_layouts_are_coplanar_so_z_is_unobservable() -> None:
    # docs/errata.md T2/T4: with every beacon at z = 5 the linearized matrix A of
    # eq 5.15 (rows B_i - B_0) has rank 2, and A.4's duplicate gives a zero row.
    pos: dict[str, list[list[float]]] = {}
    for r in raw("transmitters")["records"]:
        pos.setdefault(r["layout"], []).append(r["T_transmitter_world"])
    for layout, points in pos.items():
        b = np.asarray(points, float)
        a = b[1:] - b[0]
        assert np.linalg.matrix_rank(a) == 2, layout
        assert np.all(a[:, 2] == 0), layout
    a_moving = np.asarray(pos["moving"], float)[1:] - np.asarray(pos["moving"][0], float)
    assert [i + 1 for i in np.flatnonzero(~a_moving.any(axis=1))] == [7]


def test_stationary_layouts_are_nested() -> None:
    pos: dict[str, list[list[float]]] = {}
    for r in raw("transmitters")["records"]:
        pos.setdefault(r["layout"], []).append(r["T_transmitter_world"])
    assert pos["stationary_8"][:4] == pos["stationary_4"]
    assert pos["stationary_14"][:8] == pos["stationary_8"]


# ---------------------------------------------------------------------------
# Result tables 8.1-8.12
# ---------------------------------------------------------------------------

RESULT_ROWS = [
    (rec["table"], row_name, row)
    for rec in raw("results")["records"]
    for row_name, row in rec["rows"].items()
    if row is not None
]


def _interval(text: str) -> tuple[Decimal, Decimal]:
    value = Decimal(text)
    half = Decimal(5) * Decimal(10) ** (value.as_tuple().exponent - 1)  # type: ignore[operator]
    return value - half, value + half


def _std_matches_variance(row: dict[str, str]) -> bool:
    s_lo, s_hi = _interval(row["std"])
    v_lo, v_hi = _interval(row["variance"])
    # Both are rounded: consistent iff [s_lo^2, s_hi^2] meets [v_lo, v_hi].
    return s_lo * s_lo <= v_hi and v_lo <= s_hi * s_hi


@pytest.mark.parametrize(
    ("table", "row_name", "row"), RESULT_ROWS, ids=[f"{t}-{n}" for t, n, _ in RESULT_ROWS]
)
def test_std_squared_matches_variance_within_printing_precision(
    table: str, row_name: str, row: dict[str, str]
) -> None:
    flags = next(r["flags"] for r in raw("results")["records"] if r["table"] == table)
    consistent = _std_matches_variance(row)
    # An inconsistent row must be flagged (never edited); a flagged row must be
    # really inconsistent.
    assert consistent != ("std_variance_inconsistent" in flags), (
        f"Table {table} {row_name}: std {row['std']}^2 = {float(row['std']) ** 2:.6g} vs "
        f"variance {row['variance']}"
    )


def test_std_variance_check_can_fail() -> None:
    # The interval test rejects a row whose std is off by one printed digit.
    assert _std_matches_variance({"std": "0.3421", "variance": "0.1170"})
    assert not _std_matches_variance({"std": "0.3431", "variance": "0.1170"})
    assert not _std_matches_variance({"std": "0.0072", "variance": "5.32e-5"})


def test_result_tables_units_and_rows() -> None:
    recs = {r["table"]: r for r in raw("results")["records"]}
    assert list(recs) == [f"8.{i}" for i in range(1, 13)]
    orientation = {"8.2", "8.4", "8.8", "8.11", "8.12"}
    for table, rec in recs.items():
        assert rec["quantity"] == ("orientation" if table in orientation else "position")
        assert rec["unit"] == ("rad" if table in orientation else "m")
        assert "variance_unit_misprinted" in rec["flags"]
        assert ("orientation_unit_misprinted" in rec["flags"]) == (table in orientation)
        assert rec["printed_units"] == {"mean": "[m]", "variance": "[m]", "std": "[m]"}
        # Outdoor orientation comes from the IMU alone: no "Odometry" row (8.2.1).
        assert (rec["rows"]["odometry"] is None) == (table in {"8.8", "8.11", "8.12"})


def _mean(table: str, row: str) -> float:
    rec = next(r for r in raw("results")["records"] if r["table"] == table)
    return float(rec["rows"][row]["mean"])


@pytest.mark.parametrize(
    ("claim", "before", "after", "percent"),
    [
        (
            "8.1.1: fusion improves position by about 41%",
            ("8.1", "odometry"),
            ("8.1", "odometry_imu"),
            41,
        ),
        (
            "8.1.1: fusion improves orientation by about 40%",
            ("8.2", "odometry"),
            ("8.2", "odometry_imu"),
            40,
        ),
        (
            "8.1.2: fusion improves position by about 19%",
            ("8.3", "odometry"),
            ("8.3", "odometry_imu"),
            19,
        ),
        (
            "8.2.1: 4 -> 14 transmitters, odometry error down about 47%",
            ("8.5", "odometry"),
            ("8.7", "odometry"),
            47,
        ),
        (
            "8.2.1: 4 -> 14 transmitters, fused error down about 39%",
            ("8.5", "odometry_imu"),
            ("8.7", "odometry_imu"),
            39,
        ),
        (
            "8.2.1: fusion almost 59% better (14 transmitters)",
            ("8.7", "odometry"),
            ("8.7", "odometry_imu"),
            59,
        ),
    ],
)
def test_percentages_quoted_in_chapter_8_follow_from_the_tables(
    claim: str, before: tuple[str, str], after: tuple[str, str], percent: int
) -> None:
    gain = 100.0 * (1.0 - _mean(*after) / _mean(*before))
    assert abs(gain - percent) <= 1.0, f"{claim}: tables give {gain:.1f}%"


# ---------------------------------------------------------------------------
# Scenarios (eqs 8.1-8.4), typed again from the equations
# ---------------------------------------------------------------------------

EQUATIONS = {
    # name: (equation, x0, theta0, x1, theta1, v [m/s])
    "indoor_stationary": ("eq 8.1", [65, 13, 0.35], [0, 0, 0], None, None, 0),
    "indoor_moving": ("eq 8.2", [70, 13, 0.35], [0, 0, 0], [103, 100, 0.35], [0, 0, 0], 5),
    "outdoor_stationary_4": ("eq 8.3", [-37, -80, 0.35], [0, 0, 1.57], None, None, 0),
    "outdoor_stationary_8": ("eq 8.3", [-37, -80, 0.35], [0, 0, 1.57], None, None, 0),
    "outdoor_stationary_14": ("eq 8.3", [-37, -80, 0.35], [0, 0, 1.57], None, None, 0),
    "outdoor_moving_80": (
        "eq 8.4",
        [-37, -80, 0.35],
        [0, 0, 1.57],
        [12.5, -13, 0.35],
        [0, 0, 1.57],
        5,
    ),
    "outdoor_moving_75": (
        "eq 8.4",
        [-37, -80, 0.35],
        [0, 0, 1.57],
        [12.5, -13, 0.35],
        [0, 0, 1.57],
        5,
    ),
}


@pytest.mark.parametrize("name", sorted(EQUATIONS))
def test_scenario_poses_match_eqs_8_1_to_8_4(name: str) -> None:
    rec = next(r for r in raw("scenarios")["records"] if r["name"] == name)
    eq, x0, th0, x1, th1, v = EQUATIONS[name]
    assert rec["table"] == eq
    assert rec["start_position"] == x0 and rec["start_orientation"] == th0
    assert rec["end_position"] == x1 and rec["end_orientation"] == th1
    assert rec["speed_m_s"] == v


def test_scenario_cutoffs_durations_gates_and_links() -> None:
    recs = {r["name"]: r for r in raw("scenarios")["records"]}
    assert {k: r["rssi_cutoff_dbm"] for k, r in recs.items()} == {
        "indoor_stationary": None,
        "indoor_moving": None,
        "outdoor_stationary_4": -85,
        "outdoor_stationary_8": -85,
        "outdoor_stationary_14": -85,
        "outdoor_moving_80": -80,
        "outdoor_moving_75": -75,
    }
    assert recs["indoor_stationary"]["duration_s"] == 15  # "about 15 [s]"
    assert recs["outdoor_stationary_8"]["duration_s"] == 10  # "about 10 [s]"
    assert recs["indoor_stationary"]["ekf_initialization_s"] == [2, 3]
    assert recs["indoor_moving"]["max_tag_angle_rad"] == 1
    assert recs["indoor_moving"]["max_tag_distance_m"] == 20
    assert "speed_unit_doubtful" in recs["indoor_moving"]["flags"]
    # Every value left null is flagged not_in_thesis or is not applicable to the run.
    assert recs["indoor_moving"]["field_flags"]["duration_s"] == ["not_in_thesis"]
    tables = {r["table"] for r in raw("results")["records"]}
    layouts = set(raw("transmitters")["layouts"])
    linked = [t for r in recs.values() for t in r["result_tables"]]
    assert sorted(linked, key=lambda t: int(t.split(".")[1])) == [f"8.{i}" for i in range(1, 13)]
    assert set(linked) == tables
    for r in recs.values():
        assert (r["transmitter_layout"] is None) == (r["environment"] == "indoor")
        assert r["transmitter_layout"] is None or r["transmitter_layout"] in layouts
    for rec in raw("results")["records"]:
        assert rec["table"] in recs[rec["scenario"]]["result_tables"]


# ---------------------------------------------------------------------------
# Sensors and vehicle
# ---------------------------------------------------------------------------


def test_radio_spec_and_unprinted_path_loss_exponent() -> None:
    radio = next(r for r in raw("sensors")["records"] if r["kind"] == "radio")
    assert radio["frequency_mhz"] == 2442 and radio["tx_gain_db"] == radio["rx_gain_db"] == 2.5
    # Table 7.5 "50 [dBm] = 100 [W]": check the printed equality (eq 5.3).
    assert 10 * math.log10(radio["tx_power_w"] * 1000) == pytest.approx(radio["tx_power_dbm"])
    assert radio["path_loss_exponent"] is None
    assert radio["field_flags"]["path_loss_exponent"] == ["not_in_thesis"]
    spec = thesis.radio_spec()
    assert spec.wavelength_m == pytest.approx(0.122765, abs=1e-6)  # 299792458 / 2.442e9


def test_camera_intrinsics_against_opencv() -> None:
    cv2 = pytest.importorskip("cv2")
    spec = thesis.camera_spec()
    assert spec.focal_length_px() == pytest.approx(476.7014, abs=1e-4)
    assert spec.principal_point_px("gazebo") == (400.5, 400.5)
    assert spec.principal_point_px("geometric") == (399.5, 399.5)
    # OpenCV's fov is atan(cx/f) + atan((w-cx)/f): centre the principal point on the
    # continuous image (w/2) so that only f is under test.
    f = spec.focal_length_px()
    k = np.array([[f, 0, spec.width_px / 2], [0, f, spec.height_px / 2], [0, 0, 1]])
    fovx, fovy, *_ = cv2.calibrationMatrixValues(k, (spec.width_px, spec.height_px), 1.0, 1.0)
    np.testing.assert_allclose(spec.camera_matrix()[:2, :2], k[:2, :2])
    assert math.radians(fovx) == pytest.approx(spec.horizontal_fov_rad, abs=1e-7)
    assert math.radians(fovy) == pytest.approx(spec.horizontal_fov_rad, abs=1e-7)  # square image
    with pytest.raises(thesis.InvalidArgumentError) as err:
        spec.principal_point_px("opencv")  # type: ignore[arg-type]
    assert err.value.argument == "convention"


def test_vehicle_table_2_1_adds_up_and_wheel_is_a_cylinder() -> None:
    specs = {s["name"]: s["value"] for s in raw("vehicle")["specs"]}
    assert specs["tare_weight"] + specs["container_capacity"] == specs["gross_weight"]
    v = thesis.vehicle_spec()
    assert v.length_m == 6.1 and v.wheel_diameter_m == 0.72
    assert v.arm_max_yaw_rad == pytest.approx(math.radians(120))
    wheel = thesis.vehicle_components()["Wheel"]
    r, h = wheel.dimensions_m[0] / 2, wheel.dimensions_m[1]
    assert wheel.dimensions_m[0] == v.wheel_diameter_m  # Tables 7.2 and 2.1 agree
    assert wheel.inertia_kg_m2[1] == pytest.approx(wheel.mass_kg * r**2 / 2, rel=0.02)
    assert wheel.inertia_kg_m2[0] == pytest.approx(wheel.mass_kg * (3 * r**2 + h**2) / 12, rel=0.02)


def test_imu_and_laser() -> None:
    imu = thesis.imu_spec()
    assert imu.rate_hz == 15 and imu.noise_parameter == 0.1 and imu.ideal
    np.testing.assert_array_equal(imu.t_i_v, 0)
    np.testing.assert_array_equal(imu.accelerometer_bias, 0)
    laser = thesis.laser_spec()
    assert laser.count == 4
    assert laser.scan_angle_rad == pytest.approx(math.pi)
    assert laser.angular_resolution_rad == pytest.approx(math.radians(0.25))
    assert (laser.range_min_m, laser.range_max_m) == (0.1, 50.0)
    assert "mounts" in laser.field_flags


# ---------------------------------------------------------------------------
# Loaders: content, types, immutability
# ---------------------------------------------------------------------------


def test_loaders_return_the_file_contents_read_only() -> None:
    rig = thesis.camera_rig()
    assert list(rig) == ["right", "front", "left"]
    markers = thesis.marker_map()
    layouts = thesis.transmitter_layouts()
    arrays = [m.R_c_v for m in rig.values()] + [m.t_c_v for m in rig.values()]
    arrays += [m.R_t_w for m in markers.values()] + [m.t_t_w for m in markers.values()]
    arrays += [lay.positions for lay in layouts.values()]
    for arr in arrays:
        assert arr.dtype == np.float64
        assert not arr.flags.writeable
        with pytest.raises(ValueError, match="read-only"):
            arr[0] = 1.0
    for rec in raw("marker_map")["records"]:
        m = markers[rec["id"]]
        np.testing.assert_array_equal(m.R_t_w, rec["R_tag_world"])
        np.testing.assert_array_equal(m.t_t_w, rec["T_tag_world"])
        assert m.size == 1.0 and m.table == rec["table"] and m.flags == tuple(rec["flags"])
    assert layouts["moving"].positions.shape == (14, 3)
    assert dict(layouts["moving"].flags) == {0: ("duplicate_position",), 7: ("duplicate_position",)}
    np.testing.assert_array_equal(layouts["stationary_14"].ids, np.arange(14))
    with pytest.raises(AttributeError):
        markers[0].id = 5  # type: ignore[misc]
    r, t = markers[29].pose
    assert r is markers[29].R_t_w and t is markers[29].t_t_w
    assert rig["front"].pose[0] is rig["front"].R_c_v


def test_result_tables_loader() -> None:
    tables = thesis.result_tables()
    assert list(tables) == [f"8.{i}" for i in range(1, 13)]
    t = tables["8.2"]
    assert t.quantity == "orientation" and t.unit == "rad"
    odo = t.rows["odometry"]
    assert odo is not None
    assert (odo.mean, odo.variance, odo.std) == (0.0115, 5.12e-5, 0.0072)
    assert odo.half_ulp("variance") == pytest.approx(0.005e-5)
    assert tables["8.1"].rows["odometry_imu"].half_ulp("std") == pytest.approx(5e-5)  # type: ignore[union-attr]
    assert tables["8.8"].rows["odometry"] is None


def test_scenarios_loader() -> None:
    s = thesis.scenarios()
    assert s["outdoor_moving_75"].rssi_cutoff_dbm == -75
    assert s["outdoor_moving_75"].transmitter_layout == "moving"
    assert s["indoor_stationary"].ekf_initialization_s == (2.0, 3.0)
    assert s["indoor_moving"].duration_s is None
    end = s["indoor_moving"].end_position
    assert end is not None
    np.testing.assert_array_equal(end, [103, 100, 0.35])
    assert s["outdoor_stationary_8"].start_orientation[2] == 1.57


def test_document_info() -> None:
    info = thesis.document_info("marker_map")
    assert info.source.year == 2020 and "Table A.6" in " ".join(info.source.sections)
    assert set(info.flags) == {"duplicate_pose", "different_height", "rotated_in_plane"}
    assert "z out of the marker" in info.conventions["marker_frame"]
    with pytest.raises(thesis.InvalidArgumentError):
        thesis.document_info("nope")


# ---------------------------------------------------------------------------
# Loaders reject corrupted copies
# ---------------------------------------------------------------------------


@pytest.fixture
def copy_root(tmp_path: Path) -> Path:
    root = tmp_path / "thesis"
    shutil.copytree(DATA, root)
    return root


def _edit(root: Path, name: str, change: Any) -> None:
    path = root / f"{name}.json"
    data = json.loads(path.read_text(encoding="utf-8"))
    change(data)
    path.write_text(json.dumps(data), encoding="utf-8")


def _set(keys: list[Any], value: Any) -> Any:
    def change(data: Any) -> None:
        for key in keys[:-1]:
            data = data[key]
        data[keys[-1]] = value

    return change


CORRUPTIONS = [
    ("marker_map", thesis.marker_map, _set(["version"], 2), "version"),
    ("marker_map", thesis.marker_map, _set(["schema"], "other"), "schema"),
    (
        "marker_map",
        thesis.marker_map,
        _set(["records", 3, "R_tag_world"], [[1, 0], [0, 1]]),
        "records[3].R_tag_world",
    ),
    (
        "marker_map",
        thesis.marker_map,
        _set(["records", 3, "T_tag_world"], [1, 2]),
        "records[3].T_tag_world",
    ),
    ("marker_map", thesis.marker_map, _set(["records", 3, "id"], 0), "records[3].id"),
    (
        "marker_map",
        thesis.marker_map,
        _set(["records", 3, "flags"], ["made_up"]),
        "records[3].flags",
    ),
    ("marker_map", thesis.marker_map, _set(["marker_size_m"], -1), "marker_size_m"),
    ("cameras", thesis.camera_rig, _set(["records", 0, "name"], "rear"), "records"),
    (
        "cameras",
        thesis.camera_rig,
        _set(["records", 1, "T_camera_vehicle"], [0, "x", 1]),
        "records[1].T_camera_vehicle",
    ),
    (
        "transmitters",
        thesis.transmitter_layouts,
        _set(["records", 0, "T_transmitter_world"], [1, 2, 3, 4]),
        "records[0].T_transmitter_world",
    ),
    (
        "transmitters",
        thesis.transmitter_layouts,
        _set(["records", 0, "layout"], "x"),
        "records[0].layout",
    ),
    (
        "results",
        thesis.result_tables,
        _set(["records", 0, "rows", "odometry", "std"], "abc"),
        "records[0].rows.odometry.std",
    ),
    (
        "results",
        thesis.result_tables,
        _set(["records", 0, "quantity"], "speed"),
        "records[0].quantity",
    ),
    (
        "scenarios",
        thesis.scenarios,
        _set(["records", 0, "start_position"], None),
        "records[0].start_position",
    ),
    (
        "sensors",
        thesis.radio_spec,
        _set(["records", 0, "frequency_mhz"], 0),
        "records[0].frequency_mhz",
    ),
    ("vehicle", thesis.vehicle_spec, _set(["specs", 0, "unit"], "furlong"), "specs[0].unit"),
]


@pytest.mark.parametrize(
    ("name", "loader", "change", "field"), CORRUPTIONS, ids=[c[3] + "@" + c[0] for c in CORRUPTIONS]
)
def test_loader_rejects_corrupted_copy(
    copy_root: Path, name: str, loader: Any, change: Any, field: str
) -> None:
    loader(root=copy_root)  # the untouched copy loads
    _edit(copy_root, name, change)
    with pytest.raises(FixtureFormatError) as err:
        loader(root=copy_root)
    assert err.value.argument == "root"
    assert f"{name}.json" in str(err.value)
    assert repr(field) in str(err.value)


def test_loader_rejects_nan_and_bad_json(copy_root: Path) -> None:
    path = copy_root / "marker_map.json"
    path.write_text(
        path.read_text(encoding="utf-8").replace("100.2, 25, 3.5", "NaN, 25, 3.5"), encoding="utf-8"
    )
    with pytest.raises(FixtureFormatError, match="finite"):
        thesis.marker_map(root=copy_root)
    path.write_text("{not json", encoding="utf-8")
    with pytest.raises(FixtureFormatError, match="not valid JSON"):
        thesis.marker_map(root=copy_root)
    path.unlink()
    with pytest.raises(FixtureFormatError, match="cannot read"):
        thesis.marker_map(root=copy_root)
