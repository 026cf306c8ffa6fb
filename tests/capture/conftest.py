"""Shared fixtures of the capture tests: renderers of the sim camera."""
import numpy as np
import pytest

from services.capture import render


@pytest.fixture(scope="module")
def renderer():
    return render.Renderer(seed=3)


@pytest.fixture(scope="module")
def white_renderer():
    """A plain white plane over mid grey: its silhouette is easy to measure."""
    return render.Renderer(texture=np.full((100, 80, 3), 255, np.uint8), seed=3)
