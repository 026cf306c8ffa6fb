"""services/hardware/sonar_world.py: rays against circles and segments, and a ring's ranges."""
import math

import pytest

from services.hardware.sonar_world import SonarWorld, ray_circle, ray_segment, sonar_ranges
from services.hardware.sonar import P3AT_RING, Transducer


def test_ray_circle_hits_misses_and_inside():
    assert ray_circle(0, 0, 1, 0, 3, 0, 1) == pytest.approx(2.0)
    assert ray_circle(0, 0, 1, 0, 3, 0.999, 1) == pytest.approx(3.0 - math.sqrt(1 - 0.999**2))  # grazing
    assert ray_circle(0, 0, 1, 0, 3, 1.01, 1) == math.inf
    assert ray_circle(0, 0, 1, 0, -3, 0, 1) == math.inf  # behind
    assert ray_circle(0, 0, 1, 0, 0.5, 0, 1) == 0.0  # inside


def test_ray_segment_hits_misses_and_parallel():
    assert ray_segment(0, 0, 1, 0, 2, -1, 2, 1) == pytest.approx(2.0)
    d = math.sqrt(0.5)
    assert ray_segment(0, 0, d, d, 2, -1, 2, 5) == pytest.approx(2.0 * math.sqrt(2))
    assert ray_segment(0, 0, 1, 0, 2, 0.5, 2, 1) == math.inf  # passes below its end
    assert ray_segment(0, 0, 1, 0, -2, -1, -2, 1) == math.inf  # behind
    assert ray_segment(0, 0, 1, 0, 1, 0, 3, 0) == math.inf  # parallel (on the line: no echo modelled)


def test_ranges_follow_the_robot_pose_and_the_beam():
    ahead = [Transducer(0.2, 0.0, 0.0)]
    world = SonarWorld(circles=[(0.0, 3.0, 0.5)])
    # robot at the origin facing +y: the person is 3 m ahead of the base, 2.3 m of the transducer
    assert sonar_ranges((0.0, 0.0, math.pi / 2), ahead, world, 5.0) == pytest.approx([2.3])
    # facing +x: 90 deg off the beam, nothing
    assert sonar_ranges((0.0, 0.0, 0.0), ahead, world, 5.0) == [5.0]
    # 10 deg off the axis: still inside the 15 deg half beam, a little farther
    r = sonar_ranges((0.0, 0.0, math.pi / 2 - math.radians(10)), ahead, world, 5.0)[0]
    assert 2.3 < r < 2.5
    assert sonar_ranges((0.0, 0.0, math.pi / 2), ahead, world, 2.0) == [2.0]  # capped
    assert sonar_ranges((0.0, 0.0, math.pi / 2), ahead, world, 5.0, rays=1) == pytest.approx([2.3])


def test_a_ring_in_a_corridor_hears_both_walls():
    world = SonarWorld(segments=[(-10, 1.0, 10, 1.0), (-10, -1.0, 10, -1.0)])
    ranges = sonar_ranges((0.0, 0.0, 0.0), P3AT_RING, world, 4.335)
    assert ranges[0] == pytest.approx(1.0 - 0.136, abs=1e-6) and ranges[7] == pytest.approx(1.0 - 0.136, abs=1e-6)
    # transducer 3 points 10 deg left: its beam's outer ray (25 deg) meets the left wall
    assert ranges[3] == pytest.approx((1.0 - 0.027) / math.sin(math.radians(25)), abs=1e-6) == ranges[4]
    assert sonar_ranges((0.0, 0.0, 0.0), P3AT_RING, world, 10.0, half_beam_rad=0.0, rays=1)[3] == pytest.approx(
        (1.0 - 0.027) / math.sin(math.radians(10)), abs=1e-6)
    assert sonar_ranges((0.0, 0.0, 0.0), P3AT_RING, world, 4.335, only=[7, 0]) == [ranges[7], ranges[0]]
