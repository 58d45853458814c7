"""Scenario files: the shipped ones load and match the thesis; bad files name the field."""

from __future__ import annotations

import copy
import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from agvloc.fixtures.thesis import result_tables, scenarios
from agvloc.reference.errors import InvalidArgumentError
from agvloc.simulation.data.scenario import (
    INDOOR_REGIONS,
    ROADS,
    SCENARIO_DIR,
    ScenarioError,
    load_scenario,
    load_scenarios,
    parse_scenario,
    region_of,
)


def _doc(name: str) -> dict[str, Any]:
    return json.loads((SCENARIO_DIR / f"{name}.json").read_text())


def _expect(data: dict[str, Any], field: str, words: str) -> ScenarioError:
    with pytest.raises(ScenarioError) as info:
        parse_scenario(data, "case.json")
    assert info.value.argument == f"case.json: {field}", info.value
    assert words in info.value.problem
    return info.value


def test_every_thesis_scenario_has_a_file_and_every_table_a_run() -> None:
    shipped = load_scenarios()
    printed = scenarios()
    covered = {s.thesis_scenario for s in shipped.values()}
    assert set(printed) <= covered
    tables = {t for s in shipped.values() if s.thesis_scenario for t in s.result_tables}
    assert tables == set(result_tables())


def test_shipped_files_carry_the_printed_values() -> None:
    # compare with the fixtures, transcribed independently from eqs 8.1-8.4
    printed = scenarios()
    for sc in load_scenarios().values():
        if sc.thesis_scenario is None:
            continue
        t = printed[sc.thesis_scenario]
        np.testing.assert_array_equal(sc.start_position, t.start_position)
        assert sc.start_yaw == t.start_orientation[2]
        if t.end_position is not None:
            assert sc.end_position is not None
            np.testing.assert_array_equal(sc.end_position, t.end_position)
        assert sc.rssi_cutoff_dbm == t.rssi_cutoff_dbm


def test_layouts_resolve_to_tables_a1_a4() -> None:
    sc = load_scenarios()
    assert sc["outdoor_stationary_4"].transmitters.shape == (4, 3)  # type: ignore[union-attr]
    assert sc["outdoor_stationary_14"].transmitters.shape == (14, 3)  # type: ignore[union-attr]
    # Table A.4 lists 14 transmitters, two at the same point (-42, -90, 5)
    tx = sc["outdoor_moving_80"].transmitters
    assert tx is not None and tx.shape == (14, 3)
    np.testing.assert_array_equal(tx[0], tx[7])
    # Tables A.5-A.6: 29 markers, no id 19
    ids = sc["indoor_moving"].marker_ids
    assert len(ids) == 29 and 19 not in ids


def test_world_regions_hold_the_printed_poses_and_reject_others() -> None:
    assert region_of("indoor", np.array([65.0, 13.0]))
    assert region_of("indoor", np.array([95.6, 60.0]))  # corridor
    assert region_of("outdoor", np.array([-37.0, -80.0]))
    assert not region_of("indoor", np.array([80.0, 50.0]))  # between potroom 1 and 2
    assert not region_of("outdoor", np.array([0.0, -80.0]))  # off the roads
    # every transmitter of Table A.4 stands beside a road, none on one
    tx = load_scenarios()["outdoor_moving_80"].transmitters
    assert tx is not None
    inside = region_of("outdoor", tx[:, :2])
    # the rows x = -42, -31, y = -50, -40 and x = 9, 19 bound the roads: on the border at most
    for r in ROADS:
        strict = (
            (tx[:, 0] > r.x[0]) & (tx[:, 0] < r.x[1]) & (tx[:, 1] > r.y[0]) & (tx[:, 1] < r.y[1])
        )
        assert not np.any(strict), r.name
    assert np.any(inside)
    assert len(INDOOR_REGIONS) == 3


def test_missing_field_is_named() -> None:
    d = _doc("outdoor_moving_80")
    del d["rssi_cutoff_dbm"]
    _expect(d, "rssi_cutoff_dbm", "missing")


def test_unknown_field_is_named() -> None:
    d = _doc("indoor_moving")
    d["max_tag_distnce_m"] = 20
    _expect(d, "max_tag_distnce_m", "not a scenario field")


def test_wrong_type_is_named() -> None:
    d = _doc("indoor_moving")
    d["speed_m_s"] = "5"
    _expect(d, "speed_m_s", "must be a number")
    d = _doc("indoor_moving")
    d["start_position"] = [70, 13]
    _expect(d, "start_position", "3 numbers")


def test_pose_outside_the_world_is_rejected() -> None:
    d = _doc("indoor_stationary")
    d["thesis_scenario"] = None
    d["start_position"] = [80, 50, 0.35]
    _expect(d, "start_position", "outside the indoor world")
    d = _doc("outdoor_moving_80")
    d["end_position"] = [60, -13, 0.35]
    d["thesis_scenario"] = None
    _expect(d, "end_position", "outside the outdoor world")


def test_path_leaving_the_world_is_rejected() -> None:
    d = _doc("outdoor_moving_80")
    d["path"]["radii_m"] = [20.0, 12.0]  # cuts the corner off the road
    _expect(d, "path", "leaves the outdoor world")


def test_impossible_path_is_rejected() -> None:
    d = _doc("indoor_moving")
    d["path"]["middle_m"] = 5.0  # no room for the 8 m turn
    _expect(d, "path.middle_m", "no room")


def test_unknown_marker_id_is_rejected() -> None:
    d = _doc("indoor_moving")
    d["markers"] = [0, 1, 19]
    err = _expect(d, "markers[2]", "unknown marker id 19")
    assert isinstance(err, InvalidArgumentError)


def test_too_few_transmitters_are_rejected() -> None:
    d = _doc("outdoor_stationary_4")
    d["thesis_scenario"] = None
    d["transmitter_layout"] = {
        "name": "three",
        "positions": [[-45, -90, 5], [-45, -50, 5], [-29, -100, 5]],
    }
    _expect(d, "transmitter_layout.positions", "needs at least 4")
    # four entries but only three distinct points (Table A.4's duplicate, repeated)
    d["transmitter_layout"]["positions"].append([-45, -90, 5])
    _expect(d, "transmitter_layout.positions", "3 distinct")
    d["transmitter_layout"]["positions"].append([-19, -60, 5])
    sc = parse_scenario(d, "case.json")
    assert sc.transmitters is not None and sc.transmitters.shape == (5, 3)


def test_unknown_layout_is_rejected() -> None:
    d = _doc("outdoor_stationary_4")
    d["transmitter_layout"] = "stationary_5"
    _expect(d, "transmitter_layout", "unknown layout")


def test_inconsistent_heading_is_rejected() -> None:
    d = _doc("outdoor_moving_75")
    d["end_yaw_rad"] = 0.0
    _expect(d, "end_yaw_rad", "theta_1 = theta_0")


def test_disagreement_with_the_thesis_is_rejected() -> None:
    d = _doc("outdoor_moving_75")
    d["rssi_cutoff_dbm"] = -85
    _expect(d, "rssi_cutoff_dbm", "prints -75")
    d = _doc("indoor_stationary")
    d["start_position"] = [66, 13, 0.35]
    _expect(d, "start_position", "eq 8.1")


def test_bad_json_file_is_named(tmp_path: Path) -> None:
    p = tmp_path / "broken.json"
    p.write_text("{not json")
    with pytest.raises(ScenarioError) as info:
        load_scenario(p)
    assert info.value.argument == "broken.json: <file>"


def test_duplicate_names_in_a_folder_are_rejected(tmp_path: Path) -> None:
    d = _doc("indoor_moving")
    for k in ("a", "b"):
        (tmp_path / f"{k}.json").write_text(json.dumps(copy.deepcopy(d)))
    with pytest.raises(ScenarioError, match="repeats scenario"):
        load_scenarios(tmp_path)
