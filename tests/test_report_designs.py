"""The report's figures away from a single straight wall: the slide along the contact path, scene files drawn."""

import numpy as np
import pytest

from passive_haptics.records.report import _scene_of, lock_metrics


def test_slide_is_the_length_of_the_contact_path_round_a_corner():
    """10 cm along the top wall (normal −y), then 5 cm up a wall whose normal is +x: 150 mm, wherever the
    walls are (projecting both legs on one tangent, as before, gives neither)."""
    top = [(-0.001 * i, 0.45) for i in range(101)]
    left = [(-0.1, 0.45 - 0.001 * i) for i in range(1, 51)]
    xy = np.array(top + left)
    normals = np.array([(0.0, -1.0)] * len(top) + [(1.0, 0.0)] * len(left))
    n = len(xy)
    stamps = np.arange(n, dtype=np.int64) * 1000
    wc = {"source_stamp_ns": stamps, "penetration_m": np.full(n, 1e-3), "normal": normals, "endpoint_m": xy,
          "in_contact": np.ones(n, dtype=bool)}
    bc = {"source_stamp_ns": stamps, "mode": np.zeros((n, 2), dtype=int)}
    truth = {"source_stamp_ns": stamps, "stamp_ns": stamps, "sim_time_s": stamps * 1e-9,
             "hand_force_N": np.zeros((n, 2))}
    out = lock_metrics(bc, wc, truth)
    assert out["slide_m"] == pytest.approx(0.150, abs=1e-9)
    wc["in_contact"][100] = False  # leaving the wall breaks the path: the step across the gap is not a slide
    assert lock_metrics(bc, wc, truth)["slide_m"] == pytest.approx(0.148, abs=1e-9)


def test_the_true_slide_is_the_path_of_the_true_endpoint_without_the_counts_back_and_forth():
    """The logged endpoint steps 0.2 mm back and forth along the wall (+0.1, −0.3 mm) while the true one moves 10 cm
    smoothly: the logged path is 0.2 m, the true one 0.1 m; without the truth's endpoint no true slide."""
    n = 1001
    true_x = -1e-4 * np.arange(n)
    xy = np.stack([true_x + 2e-4 * (np.arange(n) % 2), np.full(n, 0.45)], axis=1)
    stamps = np.arange(n, dtype=np.int64) * 1000
    wc = {"source_stamp_ns": stamps, "penetration_m": np.full(n, 1e-3), "normal": np.tile([0.0, -1.0], (n, 1)),
          "endpoint_m": xy, "in_contact": np.ones(n, dtype=bool)}
    bc = {"source_stamp_ns": stamps, "mode": np.zeros((n, 2), dtype=int)}
    truth = {"source_stamp_ns": stamps, "stamp_ns": stamps, "sim_time_s": stamps * 1e-9,
             "hand_force_N": np.zeros((n, 2)), "endpoint_m": np.stack([true_x, np.full(n, 0.45)], axis=1)}
    out = lock_metrics(bc, wc, truth)
    assert out["slide_m"] == pytest.approx(0.2, abs=1e-9) and out["slide_true_m"] == pytest.approx(0.1, abs=1e-9)
    del truth["endpoint_m"]
    assert lock_metrics(bc, wc, truth)["slide_true_m"] is None


def test_scene_file_walls_are_the_reports_walls(tmp_path):
    scene = tmp_path / "scene.toml"
    scene.write_text('[[walls]]\nid = "ring"\ntype = "circle"\ncenter_m = [0.0, 0.5]\nradius_m = 0.05\nstiffness_N_m = 1000.0\n')
    got = _scene_of({"walls": [], "scene_file": str(scene)})
    assert [w.id for w in got.walls] == ["ring"]
    assert [w.id for w in _scene_of({"walls": [{"id": "w", "type": "half_plane", "point_m": [0, 0.45],
                                                "normal": [0, -1], "stiffness_N_m": 10.0}]}).walls] == ["w"]
    assert _scene_of({"scene_file": str(tmp_path / "missing.toml")}) is None


def test_a_push_into_a_corner_is_a_hold_not_a_lock():
    """Every brake stuck, the hand pushing 3 N along the top wall: a lock on the top wall alone, but not in
    wall_corner's corner, where that push runs into the side wall (60° wedge; issue 25: the old figure counted
    the corner's hold, 0.051 s with flickering labels, 0.875 s with steady ones)."""
    from passive_haptics.environment import scene_from_dict

    n = 200
    stamps = np.arange(n, dtype=np.int64) * 1_000_000
    corner = (-0.0605, 0.4505)  # just inside both walls
    wc = {"source_stamp_ns": stamps, "penetration_m": np.full(n, 5e-4), "normal": np.tile([0.0, -1.0], (n, 1)),
          "endpoint_m": np.tile(corner, (n, 1)), "in_contact": np.ones(n, dtype=bool)}
    bc = {"source_stamp_ns": stamps, "mode": np.full((n, 2), 2, dtype=int)}  # STICK
    truth = {"source_stamp_ns": stamps, "stamp_ns": stamps, "sim_time_s": stamps * 1e-9,
             "hand_force_N": np.tile([-3.0, 7.0], (n, 1))}  # left along the top wall, and up into it
    top = {"id": "top", "type": "half_plane", "point_m": [0.0, 0.45], "normal": [0.0, -1.0], "stiffness_N_m": 2000.0}
    side = {"id": "side", "type": "half_plane", "point_m": [-0.06, 0.45], "normal": [0.8660254, 0.5],
            "stiffness_N_m": 2000.0}
    assert lock_metrics(bc, wc, truth)["longest_lock_s"] == pytest.approx(0.2, abs=2e-3)
    assert lock_metrics(bc, wc, truth, scene=scene_from_dict({"walls": [top]}))["longest_lock_s"] == pytest.approx(0.2, abs=2e-3)
    assert lock_metrics(bc, wc, truth, scene=scene_from_dict({"walls": [top, side]}))["longest_lock_s"] == 0.0


def test_a_lock_is_the_devices_truth_not_the_labels():
    """The modes' labels flicker with noise while the device stays held (the 3-link on Fig. 7(a): 0.125 s by the
    labels of stick_filter=none, 0.663 s in the truth); the truth decides when the log has it."""
    n = 300
    stamps = np.arange(n, dtype=np.int64) * 1_000_000
    wc = {"source_stamp_ns": stamps, "penetration_m": np.full(n, 1e-3), "normal": np.tile([0.0, -1.0], (n, 1)),
          "endpoint_m": np.tile([0.0, 0.451], (n, 1)), "in_contact": np.ones(n, dtype=bool)}
    modes = np.full((n, 2), 2, dtype=int)
    modes[::20, 0] = 1  # a slip label every 20 samples
    bc = {"source_stamp_ns": stamps, "mode": modes}
    truth = {"source_stamp_ns": stamps, "stamp_ns": stamps, "sim_time_s": stamps * 1e-9,
             "hand_force_N": np.tile([3.0, 7.0], (n, 1)), "qdot_rad_s": np.zeros((n, 2)),
             "brake_capacity_N_m": np.ones((n, 2))}
    assert lock_metrics(bc, wc, truth)["longest_lock_s"] == pytest.approx(0.3, abs=2e-3)
    truth["qdot_rad_s"][150] = [0.0, 1e-4]  # joint 2 moves for one sample
    assert lock_metrics(bc, wc, truth)["longest_lock_s"] == pytest.approx(0.149, abs=2e-3)
    del truth["qdot_rad_s"]  # no truth of the velocities: the labels
    assert lock_metrics(bc, wc, truth)["longest_lock_s"] == pytest.approx(0.019, abs=2e-3)
