"""Ingest: lazy frame readers for a toss (frame folder or video) and its toss.json.

- :mod:`coinvision.ingest.frames`: ``Frame``, the ``FrameSequence`` interface and its readers
  ``ImageFolder``, ``ImageFiles``, ``PrefixGroup``, ``VideoFile``.
- :mod:`coinvision.ingest.toss`: ``open_toss`` (a toss's frames, metadata and frame rate) and
  ``find_tosses`` (the tosses under a batch root).
- :mod:`coinvision.ingest.metadata`: ``TossMeta``, the contents of ``toss.json``.

Nothing is imported here, so that importing the package stays cheap (OpenCV is loaded by
``frames``).
"""
