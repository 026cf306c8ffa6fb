"""The simulated camera: renders what the robot's camera sees of the sim world (pure numpy/OpenCV).

One concept per module: ``textures`` (the shirt print, sample images, noise), ``background``
(the world-anchored floor and wall), ``lens`` (distortion and motion blur), ``renderer``
(the :class:`Renderer`), ``template`` (the ideal enrolment view). World geometry (frames,
poses, the camera mount) is shared/geometry.py. The names below are the package's public
face, so that callers import ``services.capture.render`` without knowing the module split.
"""
from services.capture.render.background import Background
from services.capture.render.lens import DEFAULT_EXPOSURE_S, Lens, blur_vectors, smear, smear_reach
from services.capture.render.renderer import Renderer, RenderInfo, cached_renderer, render_view
from services.capture.render.template import Template, fronto_parallel_template
from services.capture.render.textures import load_texture

__all__ = ["Background", "DEFAULT_EXPOSURE_S", "Lens", "blur_vectors", "smear", "smear_reach", "Renderer", "RenderInfo",
           "cached_renderer", "render_view", "Template", "fronto_parallel_template", "load_texture"]
