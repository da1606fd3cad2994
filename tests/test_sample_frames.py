"""The background model's sample frames decoded once (coinvision.measure.sample_frames)."""

from __future__ import annotations

import json
from collections import Counter
from types import SimpleNamespace

import numpy as np

from coinvision.ingest.toss import open_toss
from coinvision.measure.background import choose_segmentation, sample_indices
from coinvision.measure.config import MeasureConfig
from coinvision.measure.frame import measure_frames
from coinvision.measure.sample_frames import SampleFrames, hold_sample
from coinvision.measure.table import COLUMNS, format_csv, measurement_rows
from coinvision.pipeline import analyse_toss
from coinvision.pipeline_config import load_pipeline
from coinvision.synth.camera import CameraParams
from coinvision.synth.render import RenderParams
from coinvision.synth.scene import SceneParams, render_scene
from coinvision.synth.simulate import TossParams


class _Counting:
    """A lazy reader: frame i made (a copy of its image: a new array, as a decoder's) on
    each access, counted in ``reads``."""

    def __init__(self, images: list[np.ndarray], fps: float = 600.0) -> None:
        self.images, self.fps = images, fps
        self.reads: Counter[int] = Counter()

    def __len__(self) -> int:
        return len(self.images)

    def __getitem__(self, i: int) -> SimpleNamespace:
        self.reads[i] += 1
        return SimpleNamespace(index=i, t=i / self.fps, image=self.images[i].copy())

    def __iter__(self):
        return (self[i] for i in range(len(self)))


def _wood_clip(n: int = 36) -> list[np.ndarray]:
    toss = TossParams(n_frames=n, fps=600.0, velocity_mm_s=(1500.0, 0.0, 0.0))
    camera = CameraParams(width=200, height=150, scale_px_per_mm=48.0 / 30.6)
    frames, _ = render_scene(toss, camera, RenderParams(supersample=2, noise_sigma=1.0),
                             SceneParams(backdrop="wood"), seed=3)
    return frames


def test_sample_decoded_once_and_the_same_measurement():
    images = _wood_clip()
    cfg = MeasureConfig()
    ref_reader = _Counting(images)
    ref_choice = choose_segmentation(ref_reader, cfg)
    ref = measure_frames(ref_reader, cfg, background=ref_choice.model)
    assert ref_choice.method == "background"
    sample = sample_indices(len(images), cfg.background_frames)
    # without the cache the sample is read twice (what the cache saves)
    assert all(ref_reader.reads[i] == 2 for i in sample)

    reader = _Counting(images)
    frames = hold_sample(reader, cfg)
    choice = choose_segmentation(frames, cfg)
    assert frames.held == len(sample)
    got = measure_frames(frames, cfg, background=choice.model)
    # every frame read once, nothing held after the pass
    assert reader.reads == Counter(range(len(images)))
    assert frames.held == 0
    # the same choice and the same measurements, to the bit (frames.csv's text)
    assert choice.to_dict() == ref_choice.to_dict()
    assert np.array_equal(choice.model.image, ref_choice.model.image)
    assert (format_csv(measurement_rows(got), COLUMNS)
            == format_csv(measurement_rows(ref), COLUMNS))


def test_sample_frames_stay_lazy_and_bounded():
    n, k = 5000, 12
    tiny = [np.full((4, 4), i % 256, np.uint8) for i in range(n)]
    reader = _Counting(tiny)
    frames = hold_sample(reader, MeasureConfig(background_frames=k))
    assert isinstance(frames, SampleFrames) and not reader.reads    # nothing read yet
    sample = sample_indices(n, k)
    for i in sample:                               # the choice reads its sample ...
        frames[i]
    frames[sample[3]]                              # ... a second read is the held frame
    assert sum(reader.reads.values()) == k and frames.held == k
    most = 0
    for j, fr in enumerate(frames):                # the pass reads ahead of nothing
        assert fr.index == j and int(fr.image[0, 0]) == j % 256
        assert max(reader.reads) <= max(j, sample[-1])
        assert reader.reads[j] == 1
        most = max(most, frames.held)
    assert most <= k and frames.held == 0
    list(frames)                                    # a second pass reads every frame again
    assert reader.reads == Counter({i: 2 for i in range(n)})
    assert frames.held == 0
    assert len(frames) == n and frames.fps == reader.fps     # the sequence's attributes
    # the model off: the frames themselves (nothing to hold)
    assert hold_sample(reader, MeasureConfig(background="off")) is reader


def _short_wood_toss(tmp_path):
    """A short clip on wood (the reads are what is counted, not the estimate), opened."""
    from coinvision.synth.footage import toss_meta, write_toss

    toss = TossParams(n_frames=16, fps=600.0, velocity_mm_s=(3000.0, 0.0, 0.0))
    camera = CameraParams(width=200, height=150, scale_px_per_mm=48.0 / 30.6)
    frames, truth = render_scene(toss, camera, RenderParams(supersample=2, noise_sigma=1.0),
                                 SceneParams(backdrop="wood"), seed=3)
    write_toss(tmp_path / "t", frames, truth, toss_meta(truth))
    return open_toss(tmp_path / "t")


def test_pipeline_decodes_each_frame_once(tmp_path):
    t = _short_wood_toss(tmp_path)
    reads: Counter[int] = Counter()
    read = t.frames._read

    def counted(i: int):
        reads[i] += 1
        return read(i)

    t.frames._read = counted          # the reader's decoder, counted (test instrumentation)
    analysis = analyse_toss(t, load_pipeline("default"))
    assert analysis.segmentation is not None and analysis.segmentation.method == "background"
    assert reads == Counter(range(16))
    assert json.dumps(analysis.segmentation.to_dict())


def test_the_read_ahead_decodes_the_pass(tmp_path, monkeypatch):
    # the measurement's pass takes the frames the read-ahead's thread decoded (its queue),
    # not a decode of each on the analysis's thread: only the background model's sample,
    # read at random before the thread reaches it, may be decoded on the analysis's thread.
    # The queue is kept to 2 frames, as a long clip's is by its byte limit (a pass that
    # read the frames by index left the queue full and the thread stalled)
    import threading

    from coinvision import pipeline
    from coinvision.ingest.readahead import ReadAhead

    t = _short_wood_toss(tmp_path)
    frame_bytes = 200 * 150 * np.dtype(np.uint8).itemsize

    class SmallQueue(ReadAhead):
        def __init__(self, frames):
            super().__init__(frames, max_bytes=2 * frame_bytes)

    monkeypatch.setattr(pipeline, "ReadAhead", SmallQueue)
    where: Counter[str] = Counter()
    read = t.frames._read

    def counted(i: int):
        where[threading.current_thread().name] += 1
        return read(i)

    t.frames._read = counted          # the reader's decoder, counted (test instrumentation)
    analyse_toss(t, load_pipeline("default"))
    assert sum(where.values()) == 16
    assert where["coinvision-read-ahead"] >= 16 - MeasureConfig().background_frames
