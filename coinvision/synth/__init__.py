"""Synthetic footage: an exact rigid-body simulator and a renderer with known truth.

- :mod:`coinvision.synth.simulate`: ``TossParams`` → ``simulate`` → ``RigidMotion`` (closed-form
  torque-free motion and parabolic flight; docs/conventions.md §3).
- :mod:`coinvision.synth.camera`: ``CameraParams`` (orthographic / perspective, roll, pixel
  aspect) and the exact images of circles.
- :mod:`coinvision.synth.render`: ``RenderParams`` and ``render_toss(toss, camera, render, *,
  seed) -> (frames, truth)``.
- :mod:`coinvision.synth.footage`: ``write_toss`` (png | tiff16 | mp4 | avi, toss.json,
  truth.json — fields in docs/truth-json.md) and ``read_truth``.

Nothing is imported here, so that ``import coinvision.synth`` stays light.
"""
