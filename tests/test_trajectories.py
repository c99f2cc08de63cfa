"""Tests of the reference trajectories: derivatives, continuity, rest starts, the paper mission."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from uav_payload_env.trajectories import (
    PAPER_MISSION_DURATION,
    PAPER_MISSION_HOLD_TIME,
    PAPER_MISSION_SEGMENT_TIMES,
    PAPER_MISSION_WAYPOINTS,
    TRAJECTORY_NAMES,
    Circle,
    FigureEight,
    Hover,
    Trajectory,
    WaypointMission,
    make_trajectory,
    paper_mission,
)

# Central differences have truncation error h^2 / 6 * max|f'''| (f the differentiated signal),
# and round-off error about eps * max|f| / h. Within a leg of a quintic mission of length D and
# duration T the jerk is at most 60 D / T^3 and the snap 360 D / T^4: 2.2 m/s^3 and 2.6 m/s^4
# for the paper mission, 7.7 and 18.4 for the 2 m, 2.5 s leg of "mission" below. For the
# ramped circles and figure eights jerk and snap (measured by differencing the analytic
# acceleration) stay below 3 m/s^3 and 10 m/s^4. Positions and velocities stay below 20.
STEP = 1e-3  # finite-difference step [s]
DERIVATIVE_BOUND = 20.0  # bound on |jerk| [m/s^3] and |snap| [m/s^4]
FD_TOL = STEP**2 / 6.0 * DERIVATIVE_BOUND + 10 * np.finfo(float).eps * 20.0 / STEP

# Each join is evaluated 1e-9 s before and after; a continuous acceleration then differs by
# at most max|jerk| * 2e-9 <= 4e-8, far above round-off (about 1e-15) and far below a real jump.
JOIN_OFFSET = 1e-9
JOIN_TOL = DERIVATIVE_BOUND * 2 * JOIN_OFFSET


def _trajectories() -> dict[str, Trajectory]:
    return {
        "paper": paper_mission(),
        "mission": WaypointMission([(1.0, -1.0, 0.5), (2.0, 1.0, -1.0), (2.0, 1.0, -3.0)], [3.0, 2.5], hold_time=1.0),
        "hover": Hover((1.0, 2.0, -3.0), duration=5.0),
        "circle": Circle(),
        "circle_offset": Circle(radius=1.5, period=6.0, center=(1.0, 2.0), altitude=-3.0),
        "figure_eight": FigureEight(),
        "figure_eight_offset": FigureEight(
            amplitude=3.0, period=15.0, center=(-1.0, 0.5), altitude=-2.0, ramp_time=2.0
        ),
    }


TRAJECTORIES = _trajectories()


def _joins(trajectory: Trajectory) -> np.ndarray:
    """Times where the trajectory switches formula: leg boundaries or start and end of a ramp."""
    if isinstance(trajectory, WaypointMission):
        return trajectory.arrival_times
    if isinstance(trajectory, (Circle, FigureEight)):
        return np.array([0.0, trajectory.ramp_time])
    return np.array([0.0])


@pytest.mark.parametrize("name", TRAJECTORIES)
def test_derivatives_match_central_differences(name: str) -> None:
    trajectory = TRAJECTORIES[name]
    t = np.linspace(-0.5, trajectory.duration + 2.0, 1001)
    # The jerk of a quintic leg jumps at the joins, which makes the central difference of the
    # velocity O(h) accurate there instead of O(h^2); keep the samples a few steps away.
    t = t[np.min(np.abs(t[:, None] - _joins(trajectory)[None, :]), axis=1) > 3 * STEP]
    reference = trajectory.evaluate(t)
    forward = trajectory.evaluate(t + STEP)
    backward = trajectory.evaluate(t - STEP)
    central = (forward - backward) / (2 * STEP)
    np.testing.assert_allclose(central[:, 0], reference[:, 1], rtol=0, atol=FD_TOL)
    np.testing.assert_allclose(central[:, 1], reference[:, 2], rtol=0, atol=FD_TOL)


@pytest.mark.parametrize("name", TRAJECTORIES)
def test_position_velocity_acceleration_continuous_at_joins(name: str) -> None:
    trajectory = TRAJECTORIES[name]
    joins = _joins(trajectory)
    before = trajectory.evaluate(joins - JOIN_OFFSET)
    after = trajectory.evaluate(joins + JOIN_OFFSET)
    np.testing.assert_allclose(after, before, rtol=0, atol=JOIN_TOL)


@pytest.mark.parametrize("name", TRAJECTORIES)
def test_starts_at_rest(name: str) -> None:
    trajectory = TRAJECTORIES[name]
    start = trajectory.evaluate(0.0)
    np.testing.assert_array_equal(start[1:], np.zeros((2, 3)))
    # Before t = 0 the trajectory rests at its start point.
    np.testing.assert_array_equal(trajectory.evaluate(np.array([-5.0, -1e-3])), [start, start])


@pytest.mark.parametrize("name", ["paper", "circle", "figure_eight", "hover"])
def test_default_trajectories_start_at_origin(name: str) -> None:
    np.testing.assert_allclose(make_trajectory(name).evaluate(0.0), np.zeros((3, 3)), atol=1e-15)


@pytest.mark.parametrize("name", TRAJECTORIES)
def test_vectorised_evaluate_equals_scalar_loop(name: str) -> None:
    trajectory = TRAJECTORIES[name]
    t = np.linspace(-1.0, trajectory.duration + 1.0, 77)
    batch = trajectory.evaluate(t)
    assert batch.shape == (t.size, 3, 3)
    assert trajectory.evaluate(1.0).shape == (3, 3)
    assert trajectory.evaluate(np.float64(1.0)).shape == (3, 3)
    np.testing.assert_array_equal(batch, np.array([trajectory.evaluate(float(s)) for s in t]))


@pytest.mark.parametrize("name", TRAJECTORIES)
def test_satisfies_protocol_and_round_trips_through_json(name: str) -> None:
    trajectory = TRAJECTORIES[name]
    assert isinstance(trajectory, Trajectory)
    rebuilt = make_trajectory(json.loads(json.dumps(trajectory.to_dict())))
    assert type(rebuilt) is type(trajectory)
    assert rebuilt.duration == trajectory.duration
    t = np.linspace(-1.0, trajectory.duration + 1.0, 50)
    np.testing.assert_array_equal(rebuilt.evaluate(t), trajectory.evaluate(t))


def test_waypoints_reached_exactly_at_segment_times() -> None:
    mission = TRAJECTORIES["mission"]
    np.testing.assert_allclose(mission.arrival_times, [0.0, 3.0, 5.5])
    at_waypoints = mission.evaluate(mission.arrival_times)
    np.testing.assert_array_equal(at_waypoints[:, 0], mission.waypoints)
    np.testing.assert_array_equal(at_waypoints[:, 1:], 0.0)


def test_legs_follow_straight_lines_with_minimum_jerk_profile() -> None:
    mission = WaypointMission([(0.0, 0.0, 0.0), (2.0, -1.0, 4.0)], [4.0])
    # Halfway through a quintic leg: s = 1/2, s' = 30/16, s'' = 0.
    halfway = mission.evaluate(2.0)
    np.testing.assert_allclose(halfway[0], [1.0, -0.5, 2.0], rtol=1e-15)
    np.testing.assert_allclose(halfway[1], np.array([2.0, -1.0, 4.0]) * 30 / 16 / 4.0, rtol=1e-15)
    np.testing.assert_allclose(halfway[2], 0.0, atol=1e-15)
    # Every point lies on the segment: position = s * (w1 - w0) with s in [0, 1].
    positions = mission.evaluate(np.linspace(0.0, 4.0, 101))[:, 0]
    fraction = positions[:, 0] / 2.0
    np.testing.assert_allclose(positions, fraction[:, None] * [2.0, -1.0, 4.0], atol=1e-15)
    assert np.all(np.diff(fraction) >= 0.0)


def test_final_hold_and_beyond_duration() -> None:
    mission = paper_mission()
    end_of_motion = sum(PAPER_MISSION_SEGMENT_TIMES)
    t = np.linspace(end_of_motion, mission.duration + 10.0, 41)
    held = mission.evaluate(t)
    np.testing.assert_array_equal(held[:, 0], np.broadcast_to(PAPER_MISSION_WAYPOINTS[-1], (41, 3)))
    np.testing.assert_array_equal(held[:, 1:], 0.0)
    assert mission.hold_time == PAPER_MISSION_HOLD_TIME
    assert mission.duration == end_of_motion + PAPER_MISSION_HOLD_TIME


def test_paper_mission_numbers_and_bounds() -> None:
    mission = paper_mission()
    assert mission.duration == PAPER_MISSION_DURATION == 20.0
    np.testing.assert_array_equal(mission.waypoints, PAPER_MISSION_WAYPOINTS)
    np.testing.assert_array_equal(mission.waypoints[0], 0.0)
    # The mission moves along i, j and k (Fig. 2a-c), climbing (z decreases, k down).
    assert np.all(np.ptp(mission.waypoints, axis=0) > 0.0)
    assert mission.waypoints[-1, 2] < 0.0
    samples = mission.evaluate(np.linspace(0.0, mission.duration, 200_001))
    peak_speed = np.linalg.norm(samples[:, 1], axis=1).max()
    peak_acceleration = np.linalg.norm(samples[:, 2], axis=1).max()
    assert peak_speed <= 2.5
    assert peak_acceleration <= 1.5
    # Quintic leg: peak speed 15/8 D/T at mid-leg, peak acceleration 10/sqrt(3) D/T^2 at
    # tau = 1/2 -/+ sqrt(3)/6. The grid spacing 1e-4 s is fine enough to hit both to 1e-6.
    lengths = np.linalg.norm(np.diff(mission.waypoints, axis=0), axis=1)
    times = mission.segment_times
    np.testing.assert_allclose(peak_speed, np.max(15 / 8 * lengths / times), rtol=1e-6)
    np.testing.assert_allclose(peak_acceleration, np.max(10 / math.sqrt(3) * lengths / times**2), rtol=1e-6)


def test_hover_holds_position() -> None:
    hover = Hover((1.0, 2.0, -3.0), duration=5.0)
    states = hover.evaluate(np.linspace(-1.0, 10.0, 12))
    np.testing.assert_array_equal(states[:, 0], np.broadcast_to([1.0, 2.0, -3.0], (12, 3)))
    np.testing.assert_array_equal(states[:, 1:], 0.0)
    assert hover.duration == 5.0


def test_circle_geometry_after_ramp() -> None:
    circle = Circle(radius=1.5, period=6.0, center=(1.0, 2.0), altitude=-3.0, ramp_time=2.0)
    np.testing.assert_allclose(circle.evaluate(0.0)[0], [2.5, 2.0, -3.0], rtol=1e-15)
    states = circle.evaluate(np.linspace(2.0, 40.0, 500))
    offset = states[:, 0, :2] - [1.0, 2.0]
    rate = 2 * math.pi / 6.0
    np.testing.assert_allclose(np.linalg.norm(offset, axis=1), 1.5, rtol=1e-14)
    np.testing.assert_allclose(states[:, 0, 2], -3.0)
    np.testing.assert_allclose(np.linalg.norm(states[:, 1], axis=1), 1.5 * rate, rtol=1e-14)
    # Uniform circular motion: centripetal acceleration -w^2 (r - c), no k motion.
    np.testing.assert_allclose(states[:, 2, :2], -(rate**2) * offset, atol=1e-14)
    np.testing.assert_array_equal(states[:, 1:, 2], 0.0)
    # Beyond the duration (20 s) it keeps going round, one lap per period.
    np.testing.assert_allclose(circle.evaluate(31.0), circle.evaluate(25.0), atol=1e-12)


def test_circle_turns_from_i_towards_j() -> None:
    circle = Circle()
    # Starting at (center_x + radius, center_y), a positive rotation about k moves along +j first,
    # then bends towards -i.
    velocity = circle.evaluate(1.0)[1]
    assert velocity[1] > 0.0
    assert -0.05 * velocity[1] < velocity[0] < 0.0
    assert velocity[2] == 0.0


def test_figure_eight_shape() -> None:
    amplitude, period = 3.0, 15.0
    figure = FigureEight(amplitude=amplitude, period=period, center=(-1.0, 0.5), altitude=-2.0)
    np.testing.assert_array_equal(figure.evaluate(0.0)[0], [-1.0, 0.5, -2.0])
    t = np.linspace(0.0, 60.0, 2001)
    positions = figure.evaluate(t)[:, 0] - [-1.0, 0.5, -2.0]
    # Lemniscate of Gerono: x = a sin s and y = (a/2) sin 2s = x cos s, so y^2 = x^2 (1 - x^2/a^2).
    x, y = positions[:, 0], positions[:, 1]
    np.testing.assert_allclose(y**2, x**2 * (1 - x**2 / amplitude**2), atol=1e-12)
    np.testing.assert_allclose(positions[:, 2], 0.0)
    assert np.max(np.abs(x)) == pytest.approx(amplitude, rel=1e-4)
    assert np.max(np.abs(y)) == pytest.approx(amplitude / 2, rel=1e-4)
    # Peak speed sqrt(2) a w at the crossing point, reached once the ramp is over.
    speed = np.linalg.norm(figure.evaluate(t[t > figure.ramp_time])[:, 1], axis=1)
    assert speed.max() == pytest.approx(math.sqrt(2) * amplitude * 2 * math.pi / period, rel=1e-4)
    np.testing.assert_allclose(figure.evaluate(50.0), figure.evaluate(50.0 - period), atol=1e-12)


def test_make_trajectory_names_dicts_and_pass_through() -> None:
    assert set(TRAJECTORY_NAMES) == {"paper", "waypoints", "hover", "circle", "figure_eight"}
    assert isinstance(make_trajectory("paper"), WaypointMission)
    assert isinstance(make_trajectory("hover"), Hover)
    assert isinstance(make_trajectory("circle"), Circle)
    assert isinstance(make_trajectory("figure_eight"), FigureEight)
    circle = make_trajectory({"type": "circle", "radius": 3.0, "altitude": -1.0})
    assert isinstance(circle, Circle)
    assert circle.radius == 3.0
    assert circle.altitude == -1.0
    mission = paper_mission()
    assert make_trajectory(mission) is mission


def test_make_trajectory_rejects_unknown_or_bad_specs() -> None:
    with pytest.raises(ValueError, match="available: paper, waypoints, hover, circle"):
        make_trajectory("spiral")
    with pytest.raises(ValueError, match="unknown trajectory 'spiral'"):
        make_trajectory({"type": "spiral"})
    with pytest.raises(ValueError, match="'type'"):
        make_trajectory({"radius": 2.0})
    with pytest.raises(ValueError, match="invalid parameters for trajectory 'circle'"):
        make_trajectory({"type": "circle", "diameter": 2.0})
    with pytest.raises(ValueError, match="invalid parameters for trajectory 'waypoints'"):
        make_trajectory("waypoints")
    with pytest.raises(TypeError):
        make_trajectory(3.0)


@pytest.mark.parametrize(
    ("factory", "argument"),
    [
        (lambda: WaypointMission([0.0, 0.0, 0.0], []), "waypoints"),
        (lambda: WaypointMission([[0.0, 0.0]], []), "waypoints"),
        (lambda: WaypointMission([[0.0, 0.0, 0.0]], []), "waypoints"),
        (lambda: WaypointMission([[0.0, 0.0, 0.0], [1.0, np.nan, 0.0]], [1.0]), "waypoints"),
        (lambda: WaypointMission([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0]], [1.0, 2.0]), "segment_times"),
        (lambda: WaypointMission([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0]], [0.0]), "segment_times"),
        (lambda: WaypointMission([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0]], [-1.0]), "segment_times"),
        (lambda: WaypointMission([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0]], [np.inf]), "segment_times"),
        (lambda: WaypointMission([[0.0] * 3, [1.0, 0.0, 0.0]], [1.0], hold_time=-1), "hold_time"),
        (
            lambda: WaypointMission([[0.0] * 3, [1.0, 0.0, 0.0]], [1.0], hold_time=np.nan),
            "hold_time",
        ),
        (lambda: Hover((0.0, 0.0)), "position"),
        (lambda: Hover((0.0, 0.0, np.inf)), "position"),
        (lambda: Hover(duration=0.0), "duration"),
        (lambda: Circle(radius=0.0), "radius"),
        (lambda: Circle(period=-8.0), "period"),
        (lambda: Circle(ramp_time=0.0), "ramp_time"),
        (lambda: Circle(duration=np.nan), "duration"),
        (lambda: Circle(center=(0.0, 0.0, 0.0)), "center"),
        (lambda: Circle(altitude=np.inf), "altitude"),
        (lambda: FigureEight(amplitude=-1.0), "amplitude"),
        (lambda: FigureEight(center=(np.nan, 0.0)), "center"),
        (lambda: paper_mission().evaluate(np.zeros((2, 2))), "t"),
        (lambda: Circle().evaluate(np.nan), "t"),
    ],
)
def test_invalid_arguments_raise_value_error(factory, argument: str) -> None:
    with pytest.raises(ValueError, match=rf"^{argument} must"):
        factory()
