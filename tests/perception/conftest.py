"""Shared fixtures of the perception tests: the simulated camera, the renderer's enrolment
view and frames of the textured torso plane rendered at known poses."""
import math

import numpy as np
import pytest

from services.capture.render import Renderer, fronto_parallel_template
from services.perception.pose import matrix_from_euler
from shared.camera import sim_camera


@pytest.fixture(scope="session")
def camera():
    return sim_camera()


@pytest.fixture(scope="session")
def renderer(camera):
    return Renderer(camera, seed=3)


@pytest.fixture(scope="session")
def enrolment(renderer):
    """(template BGR image, its metric width in metres) from the fronto-parallel view at 1.5 m."""
    view = fronto_parallel_template(1.5, renderer=renderer)
    return view.image, float(view.plane_from_pixel[0, 0] * view.image.shape[1])


@pytest.fixture(scope="session")
def render(renderer):
    """render(yaw_deg, tz, tx=0, ty=0, roll_deg=0, pitch_deg=0) -> (BGR frame, R, t)."""

    def _render(yaw_deg, tz, tx=0.0, ty=0.0, roll_deg=0.0, pitch_deg=0.0, noise=2.0):
        R = matrix_from_euler(math.radians(roll_deg), math.radians(pitch_deg), math.radians(yaw_deg))
        t = np.array([tx, ty, tz])
        return renderer.render(R, t, noise_std=noise)[0], R, t

    return _render


@pytest.fixture
def follow(follow_cli):
    """A perception command (none opens a Zenoh session) in this process: (exit status, stdout, stderr)."""
    def run(*args):
        proc = follow_cli(*args)
        return proc.returncode, proc.stdout, proc.stderr
    return run
