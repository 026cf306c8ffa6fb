"""The other pedestrians (services/sim/people.py): who crosses, who walks beside, what the camera loses."""
import math

import numpy as np
import pytest

from services.sim.people import (CYCLE_S, KEEP_CLEAR_M, PASS_CLEAR_M, default_pedestrians, keep_clear, pedestrian_poses,
                                 target_visibility)
from services.sim.scenarios import Scenario
from shared.camera import sim_camera
from shared.geometry import TORSO_CENTRE_HEIGHT_M, camera_pose

CAMERA = sim_camera()


def follow_behind(scenario_name: str, distance_m: float, duration_s: float, dt: float = 0.05, keep_clear_of_robot: bool = True,
                  view_deg: float = 0.0, count: int = 3, keep_clear_of_target: bool = True):
    """A robot exactly ``distance_m`` from the walking target, ``view_deg`` off straight behind
    it (0: on its heading's line; the robot cuts a curve's inside), facing it, camera on it:
    per step (t, target state, people, in view, visible); the people step round the robot as
    in the sim unless ``keep_clear_of_robot`` is False (their paths alone), and round the
    target unless ``keep_clear_of_target`` is False; ``count`` people (1: the crosser alone)."""
    scenario = Scenario(scenario_name, 1.0, 0, start=(distance_m, 0.0, 0.0))

    def path(t):
        s = scenario.state(max(0.0, t))
        return s.path_x_m, s.path_y_m, s.path_heading_rad

    people = default_pedestrians(count)
    out = []
    for k in range(int(duration_s / dt)):
        t = k * dt
        p = scenario.state(t)
        th = p.path_heading_rad + math.radians(view_deg)
        rx, ry = p.path_x_m - distance_m * math.cos(th), p.path_y_m - distance_m * math.sin(th)
        T = camera_pose(rx, ry, th, math.atan2(p.y_m - ry, p.x_m - rx) - th, math.atan2(0.1, distance_m))
        camera = T[:3, 3]
        poses = pedestrian_poses(people, t, path, distance_m, robot_xy=(rx, ry) if keep_clear_of_robot else None,
                                 camera_xy=(camera[0], camera[1]), previous=out[-1][2] if out else None,
                                 target_xy=(p.x_m, p.y_m) if keep_clear_of_target else None)
        in_view, visible = target_visibility(T, CAMERA, (p.x_m, p.y_m, p.heading_rad), poses, TORSO_CENTRE_HEIGHT_M)
        out.append((t, p, poses, in_view, visible))
    return out


def hidden_spells(run, dt=0.05):
    """(start, length) of every spell with the target fully hidden."""
    spells, start = [], None
    for t, _, _, _, visible in run:
        if visible == 0.0 and start is None:
            start = t
        elif visible > 0.0 and start is not None:
            spells.append((start, t - start))
            start = None
    return spells


@pytest.mark.parametrize("scenario,distance", [("straight", 1.5), ("straight", 2.0), ("straight", 2.5), ("turn", 1.5)])
def test_someone_crosses_between_robot_and_target_every_20_s_hiding_it_half_a_second_to_two(scenario, distance):
    run = follow_behind(scenario, distance, 60.0)
    spells = hidden_spells(run)
    assert all(in_view for *_, in_view, _ in run)  # the camera looks at the target throughout
    for cycle in range(3):
        inside = [length for start, length in spells if cycle * CYCLE_S <= start < (cycle + 1) * CYCLE_S]
        assert inside and all(0.5 <= length <= 2.0 for length in inside), spells


@pytest.mark.parametrize("scenario,distance,view_deg", [("straight", 1.5, 35.0), ("circle", 1.5, -30.0), ("circle", 2.5, 25.0),
                                                      ("figure8", 2.0, 40.0)])
def test_the_crossing_hides_the_target_half_a_second_to_two_seen_from_off_its_heading(scenario, distance, view_deg):
    # The robot is seldom straight behind: it cuts the inside of curves, and the PTU looks
    # obliquely. The crossing is across the line of sight, so it hides the target as long
    # from any side (in the target's heading frame it swept slowly or turned with the view).
    # The crosser alone: seen obliquely, the companion's approach hides the target briefly too.
    run = follow_behind(scenario, distance, 60.0, view_deg=view_deg, count=1)
    spells = hidden_spells(run)
    for cycle in range(3):
        inside = [length for start, length in spells if cycle * CYCLE_S <= start < (cycle + 1) * CYCLE_S]
        assert inside and all(0.5 <= length <= 2.0 for length in inside), spells


def test_someone_walks_beside_the_target_for_a_few_seconds_every_cycle():
    run = follow_behind("straight", 1.5, 40.0)
    for cycle in range(2):
        beside = [t for t, p, poses, _, _ in run if cycle * CYCLE_S <= t < (cycle + 1) * CYCLE_S
                  and any(math.hypot(x - p.path_x_m, y - p.path_y_m) < 1.0 for x, y, _ in poses)]
        assert len(beside) * 0.05 >= 3.0


def test_people_walk_on_continuous_paths_and_face_where_they_go():
    run = follow_behind("figure8", 1.5, 45.0, keep_clear_of_robot=False)  # the paths themselves
    steps = np.array([[q[:2] for q in poses] for _, _, poses, _, _ in run])  # (time, person, xy)
    speeds = np.linalg.norm(np.diff(steps, axis=0), axis=2) / 0.05
    # Walking speeds; a jump back to the start of a path happens only out of the camera's sight
    # (more than 45 deg off the line to the target, or beyond the sim camera's 12 m).
    for k, person in zip(*np.nonzero(speeds > 3.0)):
        _, p, poses, _, _ = run[k]
        for x, y, _ in (poses[person], run[k + 1][2][person]):
            camera = np.array([p.path_x_m, p.path_y_m]) - 1.5 * np.array([math.cos(p.path_heading_rad), math.sin(p.path_heading_rad)])
            off = abs(math.remainder(math.atan2(y - camera[1], x - camera[0]) - p.path_heading_rad, 2 * math.pi))
            assert off > math.radians(45) or math.hypot(x - camera[0], y - camera[1]) > 12.0
    assert speeds[:, 0].max() < 3.0  # the crosser never jumps
    heading = np.array([[q[2] for q in poses] for _, _, poses, _, _ in run])
    motion = np.arctan2(np.diff(steps[..., 1], axis=0), np.diff(steps[..., 0], axis=0))
    moving = speeds > 0.2
    aligned = np.abs(np.angle(np.exp(1j * (heading[1:] - motion))))[moving] < 0.2
    assert aligned.mean() > 0.95  # yaw is the walking direction (over 0.1 s: a turn's first step lags)


def test_a_person_behind_the_target_hides_nothing_and_one_in_front_hides_it():
    T = camera_pose(0.0, 0.0, 0.0, 0.0, math.atan2(0.1, 1.5))
    target = (1.5, 0.0, 0.0)
    assert target_visibility(T, CAMERA, target, [], TORSO_CENTRE_HEIGHT_M) == (True, 1.0)
    assert target_visibility(T, CAMERA, target, [[3.0, 0.0, 0.0]], TORSO_CENTRE_HEIGHT_M) == (True, 1.0)
    assert target_visibility(T, CAMERA, target, [[0.8, 0.0, 1.5]], TORSO_CENTRE_HEIGHT_M) == (True, 0.0)
    half = target_visibility(T, CAMERA, target, [[0.8, 0.22, 0.0]], TORSO_CENTRE_HEIGHT_M)[1]
    assert 0.2 < half < 0.8  # a body beside the line of sight hides part of the print


def test_a_target_behind_the_camera_or_outside_the_view_is_not_in_view():
    T = camera_pose(0.0, 0.0, 0.0, 0.0, 0.0)
    assert target_visibility(T, CAMERA, (-1.5, 0.0, 0.0), [], TORSO_CENTRE_HEIGHT_M) == (False, 0.0)
    assert target_visibility(T, CAMERA, (0.5, 3.0, 0.0), [], TORSO_CENTRE_HEIGHT_M) == (False, 0.0)


def test_nobody_walks_through_the_robot():
    assert keep_clear(3.0, 0.0, (0.0, 0.0)) == (3.0, 0.0)  # far enough: as is
    assert keep_clear(0.4, 0.0, None) == (0.4, 0.0)  # no robot
    x, y = keep_clear(0.3, 0.4, (0.0, 0.0))  # 0.5 m away: out along the same direction
    assert math.hypot(x, y) == pytest.approx(KEEP_CLEAR_M) and y / x == pytest.approx(0.4 / 0.3)
    x, y = keep_clear(1.0, 2.0, (1.0, 2.0), heading_rad=0.0)  # on the centre: to the left of the heading
    assert (x, y) == pytest.approx((1.0, 2.0 + KEEP_CLEAR_M))
    # on a circle the robot cuts the inside, where the companion's path (laid out from the
    # target's) runs: nobody comes nearer than KEEP_CLEAR_M to the robot's centre
    for scenario in ("circle", "figure8", "turn"):
        run = follow_behind(scenario, 1.5, 40.0)
        nearest = min(math.hypot(q[0] - (p.path_x_m - 1.5 * math.cos(p.path_heading_rad)),
                                 q[1] - (p.path_y_m - 1.5 * math.sin(p.path_heading_rad)))
                      for _, p, poses, _, _ in run for q in poses)
        assert nearest >= KEEP_CLEAR_M - 1e-9
    # 0.9 m behind the target there is no room to cross between without coming within 0.8 m of
    # the robot: the crosser steps round its front and hides the target only briefly
    spells = hidden_spells(follow_behind("straight", 0.9, 30.0))
    assert spells and all(length < 0.5 for _, length in spells)


def test_nobody_walks_through_the_target_even_where_it_leaves_its_path():
    # escape's sidestep (60 deg and more, 1.6 m left) puts the target on the passer-by's line
    # as the passer-by comes by: without the rule the two bodies overlap
    def nearest(run):
        return min(math.hypot(x - p.x_m, y - p.y_m) for _, p, poses, _, _ in run for x, y, _ in poses)
    assert nearest(follow_behind("escape", 1.5, 40.0, keep_clear_of_target=False)) < 0.1
    for scenario in ("escape", "circle", "zigzag"):
        assert nearest(follow_behind(scenario, 1.5, 40.0)) >= PASS_CLEAR_M - 1e-9
