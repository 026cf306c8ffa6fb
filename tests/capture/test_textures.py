"""Textures of the sim world (services/capture/render/textures.py)."""
import cv2
import numpy as np

from services.capture import render


def test_texture_is_a_real_photo_with_the_torso_aspect():
    texture = render.load_texture()
    assert texture.dtype == np.uint8 and texture.ndim == 3
    assert abs(texture.shape[1] / texture.shape[0] - 0.8) < 0.01
    gray = cv2.cvtColor(texture, cv2.COLOR_BGR2GRAY)
    assert cv2.Laplacian(gray, cv2.CV_64F).var() > 50  # fine detail, not a gradient
    assert len(cv2.ORB_create(500).detect(gray)) > 300
