"""Ingest: lazy frame readers for a toss (frame folder, video or camera file) and its toss.json.

- :mod:`coinvision.ingest.frames`: ``Frame``, the ``FrameSequence`` interface and its readers
  ``ImageFolder``, ``ImageFiles``, ``PrefixGroup``, ``VideoFile``.
- :mod:`coinvision.ingest.toss`: ``open_toss`` (a toss's frames, metadata and frame rate) and
  ``find_tosses`` (the tosses under a batch root).
- :mod:`coinvision.ingest.metadata`: ``TossMeta``, the contents of ``toss.json``.
- :mod:`coinvision.ingest.readers`: the registry choosing a reader by file suffix, and the
  camera-file readers ``CineFile`` (Phantom ``.cine``), ``MrawFile`` (Photron ``.mraw`` +
  ``.cihx``/``.cih``), ``SeqFile`` (NorPix ``.seq``); formats in docs/file-formats.md.
- :mod:`coinvision.ingest.imagesize`: an image file's frame size from its header, checked
  against the frame-size limit before decoding.

Nothing is imported here, so that importing the package stays cheap (OpenCV is loaded by
``frames``).
"""
