"""coinvision: the precession angle psi of tossed coins from high-speed footage.

Pipeline stages, one sub-package each, in the order the data travels::

    ingest -> measure -> normals -> estimate -> report

``geometry`` and ``physics`` hold the pure numerics that the stages share; ``synth`` makes
rendered test footage with known truth; ``batch`` runs many tosses; ``commands`` and ``cli``
are the command line. Conventions (image, camera frame, ellipse angle, normal) are those of
the project guide, section 1.
"""

__version__ = "0.1.0"
