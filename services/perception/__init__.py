"""The perception service (thesis 3.2-3.3, 3.7): template enrolment, matching, robust
homography, pose and certainty.

Pure core (numpy/OpenCV only): ``template.enrol`` -> ``Template``; ``matchers`` (sift,
asift, orb, ferns, klt) behind ``matchers.base.Matcher``; ``homography.estimate_homography``
and ``check_homography``; ``pose.pose_from_homography`` (methods ``thesis`` and ``best``);
``camera.Undistorter``; ``pipeline.Perception.process(image, stamp) -> Detection``.
Bus shell: ``service.py`` / ``__main__.py``. Figures and how-to: docs/perception.md.
"""
