"""Fig. 8's grid evaluation is eq. (1) point by point; the slice and the PNG are meaningful."""

import numpy as np
import pytest

from hapticnav.analysis.logs import column_index
from hapticnav.diagram.signals import STATE_LABELS, XYZ
from hapticnav.plots.forcefield import (
    field_on_points,
    flight_altitude_m,
    slice_field,
    write_forcefield_plot,
)
from hapticnav.systems.map_source import ground_truth_map
from hapticnav.teleop.forcefield import ForceField, VisionForceParams
from hapticnav.viz.browser import read_rgb


def test_grid_field_equals_the_force_field_at_every_point(make_scenario):
    scenario = make_scenario("map_source=ground_truth")
    occupancy = ground_truth_map(scenario, scenario.perception.occupancy)
    obstacles = occupancy.centers(2)
    target = occupancy.centers(4).mean(axis=0)
    field = ForceField(VisionForceParams())
    rng = np.random.default_rng(0)
    # Random points over the room plus points near the obstacles and the target (every branch:
    # inside d_t, outside; inside t_s, near and far attraction), and one exactly on a cube.
    points = np.vstack(
        [
            rng.uniform([-4.5, -3.5, 0.2], [4.5, 3.5, 2.5], size=(300, 3)),
            obstacles[rng.choice(len(obstacles), 50)] + rng.normal(0, 0.3, (50, 3)),
            target + rng.normal(0, 0.7, (50, 3)),
            obstacles[:1],
        ]
    )
    F, F_rep, F_att = field_on_points(field, points, obstacles, target)
    for i, p in enumerate(points):
        F_i, rep_i, att_i, _ = field(p, obstacles, target)
        np.testing.assert_allclose(F_rep[i], rep_i, atol=1e-12)
        np.testing.assert_allclose(F_att[i], att_i, atol=1e-12)
        np.testing.assert_allclose(F[i], F_i, atol=1e-12)
    assert np.abs(F_rep).max() > 1.0 and np.abs(F_att).max() > 0.5  # both terms exercised


def test_slice_field_pushes_away_from_the_box_and_pulls_to_the_target(make_scenario):
    scenario = make_scenario("map_source=ground_truth")
    occupancy = ground_truth_map(scenario, scenario.perception.occupancy)
    field = ForceField(scenario.vision_force)
    xs, ys, F = slice_field(field, occupancy, scenario, altitude_m=1.0)
    assert F.shape == (len(ys), len(xs), 3)
    box = np.array(scenario.obstacles[0].position_m)  # 0.8 m box at (0, -1.5)

    def at(x, y):
        return F[np.argmin(np.abs(ys - y)), np.argmin(np.abs(xs - x))]

    assert at(box[0] - 0.75, box[1])[0] < -0.5  # west of the box: pushed west
    assert at(box[0], box[1] + 0.75)[1] > 0.5  # north of it: pushed north
    far = at(-3.0, 2.5)  # far from the obstacles, > 1.2 m: attraction only
    to_target = np.array(scenario.target.position_m[:2]) - [-3.0, 2.5]
    assert far[:2] @ to_target > 0


def test_flight_altitude_is_the_airborne_median():
    state = np.zeros((10, len(STATE_LABELS)))
    state[:, column_index(STATE_LABELS, "z")] = [0.1, 0.1, 1.0, 1.1, 1.2, 1.0, 1.0, 0.9, 0.1, 0.1]
    assert flight_altitude_m(state) == pytest.approx(1.0)
    assert flight_altitude_m(np.zeros((3, 13)), default=1.3) == 1.3


def test_forcefield_png_is_written_and_not_blank(tmp_path, make_scenario):
    scenario = make_scenario("map_source=ground_truth")
    t = np.linspace(0, 10, 200)
    state = np.zeros((200, len(STATE_LABELS)))
    state[:, column_index(STATE_LABELS, "qw")] = 1.0
    xyz = np.column_stack([-3 + 0.5 * t, 0.1 * t, np.full(200, 1.0)])
    state[:, column_index(STATE_LABELS, *XYZ)] = xyz
    path = write_forcefield_plot(tmp_path, {"plant.vehicle_state": state}, scenario)
    image = read_rgb(path).astype(float)
    assert image.shape[0] > 300 and image.shape[1] > 400
    assert image.std() > 20.0  # a field with colour, not a blank canvas
