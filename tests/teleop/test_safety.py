"""The safety layer's maths: the limit holds, it is dissipative, it leaves tangential motion and
far-away motion alone, and the tank's ledger stays exact with it."""

import numpy as np
import pytest

from hapticnav.common.errors import ConfigError
from hapticnav.teleop.safety import MAX_PLANES, SafetyParams, SafetyPlanes, VelocityFilter
from hapticnav.teleop.tank import EnergyTank, PassivityParams
from hapticnav.teleop.virtual_slave import VirtualSlaveDynamics, VirtualSlaveParams

ROOM = [9.0, 7.0, 3.0]


def _random_case(rng, planes):
    x = rng.uniform([-4.3, -3.3, 0.2], [4.3, 3.3, 2.8])
    cubes = rng.uniform(-4.0, 4.0, (int(rng.integers(0, 60)), 3))
    planes.update(x, cubes)
    return x, planes.limits(x)


def test_projection_meets_every_limit_and_only_dissipates():
    rng = np.random.default_rng(1)
    planes = SafetyPlanes(SafetyParams(), room_size_m=ROOM)
    dyn = VirtualSlaveDynamics(VirtualSlaveParams())
    acted = 0
    for _ in range(3000):
        x, rows = _random_case(rng, planes)
        dyn.set_safety_limits(rows)
        v = rng.normal(0.0, 1.0, 3)
        forces = rng.normal(0.0, 20.0, (3, 3))
        v_mid = dyn.midpoint(v, forces)
        v_next = 2.0 * v_mid - v
        f = dyn.safety
        if f.active:
            acted += 1
            # n_i . v+ <= max(c_i, -n_i . v): the limit (or, moving away fast, no reversal).
            assert np.all(f.n @ v_next <= np.maximum(f.c, -(f.n @ v)) + 1e-12)
            # The filter's power over the step is never positive (a damper-like element).
            assert f.force @ v_mid <= 1e-12
            assert dyn.safety_dissipation >= -1e-12
        else:
            assert np.all(f.force == 0.0)
    assert acted > 300


def test_far_from_everything_and_along_a_surface_nothing_changes():
    planes = SafetyPlanes(SafetyParams(), room_size_m=ROOM)
    filt = VelocityFilter(c2=1e-3)
    # Room centre, no cubes: only the floor and the ceiling are within the activation
    # distance, and their limits are above the master's 1 m/s.
    planes.update([0.0, 0.0, 1.2], np.zeros((0, 3)))
    rows = planes.limits([0.0, 0.0, 1.2])
    used = np.any(rows[:, :3] != 0.0, axis=1)
    np.testing.assert_allclose(rows[used, :3], [[0.0, 0.0, -1.0], [0.0, 0.0, 1.0]])
    assert np.all(rows[used, 3] > 1.0)
    # 0.3 m from the +x wall's clearance limit: motion along y (tangential) is free, motion
    # towards the wall is cut to gamma * h.
    params = SafetyParams()
    x_wall = 4.5 - 0.25 - params.safe_distance_m - 0.3  # h = 0.3 m
    x = [x_wall, 0.0, 1.2]
    planes.update(x, np.zeros((0, 3)))
    filt.set_limits(planes.limits(x))
    v_u = np.array([0.0, 1.0, 0.0])
    filt.project(np.zeros(3), v_u)
    np.testing.assert_allclose(v_u, [0.0, 1.0, 0.0])
    v_u = np.array([1.0, 1.0, 0.0])
    filt.project(np.zeros(3), v_u)
    np.testing.assert_allclose(v_u, [params.gamma_per_s * 0.3, 1.0, 0.0], atol=1e-12)


def test_obstacle_plane_is_the_nearest_cube_and_clearance_uses_the_box():
    params = SafetyParams(geofence=False)
    planes = SafetyPlanes(params, cube_size_m=0.1)
    # One cube 1.0 m ahead along +x: clearance = 1.0 - 0.05 (half cube) - 0.25 (box) = 0.70.
    planes.update([0.0, 0.0, 1.0], np.array([[1.0, 0.0, 1.0], [3.0, 0.0, 1.0]]))
    h = planes.barriers([0.0, 0.0, 1.0])
    assert np.isfinite(h).sum() == 1
    assert np.min(h) == pytest.approx(0.70 - params.safe_distance_m)
    # The plane moves with the slave: 0.2 m closer, 0.2 m less.
    assert np.min(planes.barriers([0.2, 0.0, 1.0])) == pytest.approx(0.50 - params.safe_distance_m)


def test_full_deflection_towards_a_wall_stops_the_slave_at_d_safe():
    """The master at its 1 m/s limit for 10 s, straight at the +x wall: the slave's estimated
    clearance never drops below d_safe, and the ledger is exact."""
    params = SafetyParams()
    planes = SafetyPlanes(params, room_size_m=ROOM)
    slave = VirtualSlaveParams()
    dyn = VirtualSlaveDynamics(slave)
    tank = EnergyTank(PassivityParams(), VirtualSlaveDynamics(slave))
    x, v = np.array([2.0, 0.0, 1.2]), np.zeros(3)
    x_next, v_next = np.zeros(3), np.zeros(3)
    T = 1.0
    v_star = np.array([1.0, 0.0, 0.0])
    zero = np.zeros(3)
    worst = np.inf
    for k in range(10000):
        if k % 10 == 0:
            planes.update(x, np.zeros((0, 3)))
        rows = planes.limits(x).copy()
        dyn.set_safety_limits(rows)
        tank.dynamics.set_safety_limits(rows)
        s = tank.decide(T, v, v_star, zero, zero)
        T_raw, D, injected = tank.evaluate(T, v, v_star, zero, zero, s.copy(), 0.0, 0.0)
        forces = dyn.scaled_forces(v_star, zero, zero, s)
        D_slave = dyn.step(x, v, forces, x_next, v_next)
        # The tank's copy of the step is the slave's, so every power agrees exactly.
        assert D_slave == pytest.approx(D, rel=1e-12, abs=1e-15)
        ke = dyn.kinetic_energy(v)
        ke_next = dyn.kinetic_energy(v_next)
        assert ke_next - ke == pytest.approx(dyn.h * (dyn.powers.sum() - D_slave), abs=1e-12)
        T, _ = tank.account(T_raw)
        x, v = x_next.copy(), v_next.copy()
        worst = min(worst, 4.5 - 0.25 - x[0])
    assert worst >= params.safe_distance_m - 1e-9
    # It got there: the slave rests at the limit, not short of it.
    assert worst == pytest.approx(params.safe_distance_m, abs=0.01)
    assert T >= PassivityParams().min_energy_J


@pytest.mark.parametrize(
    "override, message",
    [
        ({"gamma_per_s": 0.0}, "safety.gamma_per_s: got 0.0"),
        ({"safe_distance_m": -1.0}, "safety.safe_distance_m: got -1.0"),
        ({"vehicle_half_extents_m": [0.2, 0.2]}, "safety.vehicle_half_extents_m"),
        ({"vehicle_half_extents_m": [0.2, 0.0, 0.1]}, "safety.vehicle_half_extents_m[1]"),
        ({"enabled": "yes"}, "safety.enabled: got 'yes'"),
        ({"activation_distance_m": 0.1}, "safety.activation_distance_m: got 0.1"),
        ({"rate_hz": float("nan")}, "safety.rate_hz"),
    ],
)
def test_bad_fields_are_one_line_errors(override, message):
    with pytest.raises(ConfigError) as e:
        SafetyParams(**override).validate("safety")
    assert message in str(e.value)
    assert "\n" not in str(e.value)


def test_scenario_field_is_validated(make_scenario):
    with pytest.raises(ConfigError, match=r"^safety.gamma_per_s: got -2"):
        make_scenario("safety.gamma_per_s=-2")
    assert make_scenario().safety.enabled
    assert MAX_PLANES >= 7


def test_the_floor_is_fenced_and_take_off_stays_free():
    """On the floor (before take-off) the floor's limit is 0: down is cut, up is free; in
    flight the allowed descent speed falls to 0 at d_safe above the floor."""
    params = SafetyParams()
    planes = SafetyPlanes(params, room_size_m=ROOM)
    filt = VelocityFilter(c2=1e-3)
    for z in (0.1, 0.5):
        x = [0.0, 0.0, z]
        planes.update(x, np.zeros((0, 3)))
        filt.set_limits(planes.limits(x))
        up = np.array([0.2, 0.0, 1.0])
        filt.project(np.zeros(3), up)
        np.testing.assert_allclose(up, [0.2, 0.0, 1.0])
        down = np.array([0.2, 0.0, -1.0])
        filt.project(np.zeros(3), down)
        h = z - 0.1 - params.safe_distance_m  # the box's half height is 0.1 m
        np.testing.assert_allclose(down, [0.2, 0.0, -params.gamma_per_s * max(h, 0.0)], atol=1e-12)


def test_the_fast_path_decides_as_numpy_does_even_at_the_bound():
    """``project`` skips the projection when ``N @ v_u <= c + 1e-12`` holds for every row; it
    decides on floats with a margin and leaves the close calls to numpy, so its answer is
    numpy's, including for a velocity on a limit to the last bit."""
    rng = np.random.default_rng(11)
    filt = VelocityFilter(c2=1e-3)
    decided = 0
    for k in range(4000):
        rows = np.zeros((MAX_PLANES, 4))
        used = rng.integers(0, MAX_PLANES + 1)
        normals = rng.standard_normal((used, 3))
        rows[:used, :3] = normals / np.linalg.norm(normals, axis=1)[:, None]
        rows[:, 3] = rng.uniform(-0.5, 1.0, MAX_PLANES) * (k % 3 != 0)
        v_u = rng.standard_normal(3)
        if used and k % 2:
            # Put v_u on (or a few ulps around) one row's tolerant bound.
            i = rng.integers(0, used)
            n = rows[i, :3]
            v_u += (rows[i, 3] + 1e-12 - n @ v_u) * n
            v_u *= 1.0 + rng.integers(-3, 4) * 2.0**-52
        if k % 97 == 0:
            v_u[rng.integers(0, 3)] = np.nan if k % 2 else np.inf
        filt.set_limits(rows.reshape(-1))
        with np.errstate(invalid="ignore"):  # 0 * inf in the non-finite cases
            want = bool((rows[:, :3] @ v_u <= rows[:, 3] + 1e-12).all())
            assert filt._within(v_u) == want, (k, rows, v_u)
        decided += want
    assert 0 < decided < 4000
