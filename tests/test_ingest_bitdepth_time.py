"""Any bit depth, the camera's clock, decompression bombs (issues 11 item 2 and 12).

- a render written as 12 bits in 16-bit TIFFs (max ≈ 3880) measures like the render itself
  (it gave 0 usable frames when 16-bit frames were divided by 257);
- the same 12-bit samples as a 16-bit TIFF folder, a ``.cine`` and a ``.mraw`` give the same ψ
  to 1e-9 rad;
- a frame whose header claims an absurd size is an unreadable frame, refused before decoding;
- a video's frames carry their presentation times unless the rate is given.
"""

from __future__ import annotations

import json
import logging
import struct
import zlib
from pathlib import Path

import cv2
import numpy as np
import pytest

from coinvision.cli import main
from coinvision.ingest.frames import ImageFolder, VideoFile, bits_for
from coinvision.ingest.imagesize import MAX_FRAME_PIXELS, check_image_header, header_size
from coinvision.ingest.toss import open_toss
from coinvision.measure.config import MeasureConfig
from coinvision.measure.frame import measure_frames
from coinvision.pipeline import analyse_toss
from coinvision.pipeline_config import load_pipeline
from coinvision.synth.camera_files import to_bits, write_cine, write_mraw
from coinvision.synth.footage import toss_meta
from coinvision.synth.render import RenderParams, render_toss
from coinvision.synth.simulate import TossParams


def _write_tiffs(folder: Path, frames: list[np.ndarray], truth: dict) -> Path:
    folder.mkdir(parents=True)
    for k, f in enumerate(frames):
        assert cv2.imwrite(str(folder / f"frame_{k:04d}.tiff"), f)
    (folder / "toss.json").write_text(json.dumps(toss_meta(truth).to_dict()))
    return folder


@pytest.fixture(scope="module")
def render16():
    toss = TossParams(psi=1.3, rev_s=38.0, fps=1024.0, n_frames=40)
    return render_toss(toss, render=RenderParams(noise_sigma=2.0, bit_depth=16, marker=True),
                       seed=11)


def test_bits_for():
    assert [bits_for(v) for v in (0, 1023, 1024, 3880, 4095, 4096, 16383, 65535)] == [
        10, 10, 12, 12, 12, 14, 14, 16]


def test_twelve_bits_in_sixteen_measure_like_the_render(tmp_path, render16):
    frames, truth = render16
    twelve = [to_bits(f, 12) for f in frames]
    assert 3000 < max(int(f.max()) for f in twelve) < 4096
    folder = _write_tiffs(tmp_path / "t12", twelve, truth)
    seq = ImageFolder(folder)
    assert seq.bit_depth == 12 and seq[0].bit_depth == 12
    m12 = measure_frames(seq, MeasureConfig())
    ref = measure_frames(ImageFolder(_write_tiffs(tmp_path / "t16", list(frames), truth)),
                         MeasureConfig())
    used12, used16 = sum(m.usable for m in m12), sum(m.usable for m in ref)
    assert used16 >= 30 and used12 >= used16 - 1
    both = [(a.rim.ellipse, b.rim.ellipse) for a, b in zip(m12, ref)
            if a.rim is not None and b.rim is not None]
    # 12 bits against 16: the quantisation step grows 16×, still 1/4095 of the range, far
    # below the σ = 2 grey-level noise: the rims agree to a few hundredths of a pixel
    d = [np.hypot(a.cx - b.cx, a.cy - b.cy) for a, b in both]
    assert len(both) >= 30 and np.median(d) < 0.02


@pytest.mark.slow
def test_same_12_bit_samples_as_tiff_cine_mraw_give_the_same_psi(tmp_path, render16):
    """fps 1024: frame times k/1024 s are exact in the CINE's 2**-32 s clock, so the three
    files hold the same samples and the same times; ψ must agree to 1e-9 rad (round-off)."""
    frames, truth = render16
    twelve = [to_bits(f, 12) for f in frames]
    tiffs = _write_tiffs(tmp_path / "tiff", twelve, truth)
    (tmp_path / "cam").mkdir()
    cine = write_cine(tmp_path / "cam" / "t.cine", twelve, 1024.0, packing="packed12")
    mraw, _ = write_mraw(tmp_path / "cam" / "t.mraw", twelve, 1024)
    (tmp_path / "cam" / "toss.json").write_text(json.dumps(toss_meta(truth).to_dict()))
    pipeline = load_pipeline("default")
    psi = {}
    for name, path in (("tiff", tiffs), ("cine", cine), ("mraw", mraw)):
        toss = open_toss(path)
        assert toss.frames.bit_depth == 12
        a = analyse_toss(toss, pipeline)
        assert a.ok, (name, a.error)
        psi[name] = a.estimate.psi
    assert abs(psi["cine"] - psi["tiff"]) <= 1e-9
    assert abs(psi["mraw"] - psi["tiff"]) <= 1e-9
    assert abs(psi["tiff"] - truth["motion"]["psi"]) < 0.05  # and it is the toss's ψ


def test_render_command_writes_camera_files(tmp_path):
    for fmt, names in (("cine", {"c.cine"}), ("mraw", {"c.mraw", "c.cihx"})):
        out = tmp_path / fmt / "c"
        assert main(["render", str(out), "--format", fmt, "--frames", "6", "-q"]) == 0
        assert names | {"toss.json", "truth.json"} == {p.name for p in out.iterdir()}
        truth = json.loads((out / "truth.json").read_text())
        assert truth["output"]["bit_depth"] == 12
        toss = open_toss(out)
        assert len(toss.frames) == 6 and toss.frames.bit_depth == 12
        # analysed or not (6 frames), summary.json says what the file is
        assert main([str(out), "--out", str(tmp_path / f"o_{fmt}"), "--no-plots", "-q"]) in (0, 1)
        summary = json.loads((tmp_path / f"o_{fmt}" / "summary.json").read_text())
        assert summary["camera_file"]["format"] == fmt
        assert summary["camera_file"]["bit_depth"] == 12
        assert summary["camera_file"]["frame_rate_header"] == 600.0
        assert (summary["camera_file"]["frame_rate_timestamps"] is None) == (fmt == "mraw")
    assert main(["render", str(tmp_path / "x"), "--format", "mraw", "--fps", "599.5"]) == 2


# -- decompression bombs ------------------------------------------------------------------


def _png_claiming(w: int, h: int) -> bytes:
    def chunk(kind: bytes, data: bytes) -> bytes:
        return (struct.pack(">I", len(data)) + kind + data
                + struct.pack(">I", zlib.crc32(kind + data) & 0xFFFFFFFF))

    ihdr = struct.pack(">IIBBBBB", w, h, 8, 0, 0, 0, 0)
    return (b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", ihdr)
            + chunk(b"IDAT", zlib.compress(b"\x00" * 1000)) + chunk(b"IEND", b""))


def _tiff_claiming(w: int, h: int) -> bytes:
    entries = struct.pack("<HHII", 256, 4, 1, w) + struct.pack("<HHII", 257, 4, 1, h)
    return b"II*\x00" + struct.pack("<I", 8) + struct.pack("<H", 2) + entries + b"\0" * 4


def _jpeg_claiming(w: int, h: int) -> bytes:
    app0 = b"\xff\xe0" + struct.pack(">H", 16) + b"JFIF\x00\x01\x01\x00\x00\x01\x00\x01\x00\x00"
    sof = b"\xff\xc0" + struct.pack(">HBHHB", 11, 8, h, w, 1) + b"\x01\x11\x00"
    return b"\xff\xd8" + app0 + sof + b"\xff\xd9"


BOMBS = {"png": _png_claiming(100000, 100000), "tiff": _tiff_claiming(100000, 100000),
         "jpg": _jpeg_claiming(65535, 65535)}


@pytest.mark.parametrize("ext", sorted(BOMBS))
def test_header_claiming_an_absurd_size_is_refused_before_decoding(tmp_path, ext):
    p = tmp_path / f"bomb.{ext}"
    p.write_bytes(BOMBS[ext])
    w, h = header_size(str(p))
    assert w * h > MAX_FRAME_PIXELS
    reason = check_image_header(str(p))
    assert reason is not None and f"{w}x{h}" in reason and "not decoded" in reason


def test_real_headers_are_read_right(tmp_path, rng):
    img = rng.integers(0, 255, (17, 23), dtype=np.uint8)
    for ext in ("png", "tiff", "jpg", "bmp"):
        p = tmp_path / f"a.{ext}"
        assert cv2.imwrite(str(p), img)
        assert header_size(str(p)) == (23, 17), ext
        assert check_image_header(str(p)) is None
        assert check_image_header(str(p), max_pixels=100) is not None


def test_bomb_frame_in_a_toss_is_one_warning_and_the_toss_goes_on(tmp_path, rng, caplog):
    folder = tmp_path / "toss"
    folder.mkdir()
    for k in range(4):
        cv2.imwrite(str(folder / f"f_{k:02d}.png"), rng.integers(0, 255, (20, 30), np.uint8))
    for k, ext in enumerate(sorted(BOMBS)):
        (folder / f"f_{k + 4:02d}.{ext}").write_bytes(BOMBS[ext])
    before = sorted(p.name for p in folder.iterdir())
    seq = ImageFolder(folder)
    with caplog.at_level(logging.WARNING):
        out = [seq[i] for i in range(len(seq))] + [seq[5]]
    assert [f.ok for f in out[:7]] == [True] * 4 + [False] * 3
    assert all("above the frame-size limit" in f.error for f in out[4:])
    lines = [r.getMessage() for r in caplog.records]
    assert len(lines) == 3 and all("above the frame-size limit" in m for m in lines)
    assert sorted(p.name for p in folder.iterdir()) == before
    seq.max_pixels = 100  # configurable: 20x30 = 600 px is now too big
    assert not seq[0].ok and "above the frame-size limit of 100 px" in seq[0].error


def test_folder_of_bombs_exits_like_unreadable_frames(tmp_path, capsys):
    folder = tmp_path / "bombs"
    folder.mkdir()
    for ext, data in BOMBS.items():
        (folder / f"frame.{ext}").write_bytes(data)
    before = sorted(p.name for p in folder.iterdir())
    assert main([str(folder), "--out", str(tmp_path / "out"), "--no-plots"]) == 1
    err = capsys.readouterr().err
    assert "Traceback" not in err
    for ext in BOMBS:
        assert sum(f"frame.{ext}" in line and "frame-size limit" in line
                   for line in err.splitlines()) >= 1
    assert sorted(p.name for p in folder.iterdir()) == before


# -- a video's clock ----------------------------------------------------------------------


def test_video_frames_carry_presentation_times_unless_the_rate_is_given(tmp_path):
    path = tmp_path / "v" / "clip.mp4"
    path.parent.mkdir()
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"mp4v"), 240.0, (32, 24), False)
    for k in range(10):
        writer.write(np.full((24, 32), 20 * k, np.uint8))
    writer.release()
    video = VideoFile(path)
    ts = video.scan_timestamps()
    # the container's times as FFmpeg reports them: k/240 s (to its rounding, 1 µs)
    np.testing.assert_allclose(ts, np.arange(10) / 240.0, atol=1e-6)
    assert [video[k].t for k in range(10)] == list(ts)
    fresh = VideoFile(path)  # no scan: each frame's own time, as it is decoded
    assert fresh[7].t == ts[7] and fresh.timestamps is None
    from coinvision.pipeline import summary_dict

    toss = open_toss(path)  # no rate given: the presentation times, and the rate from them
    assert toss.fps_source == "video" and toss.frames.use_timestamps
    summary = summary_dict(analyse_toss(toss, load_pipeline("default")))
    assert summary["camera_file"]["format"] == "video"
    assert summary["camera_file"]["frame_rate_timestamps"] == pytest.approx(240.0, rel=1e-3)
    (path.parent / "toss.json").write_text('{"fps": 1000}')
    toss = open_toss(path)  # the rate is given: t = index / fps
    assert toss.fps_source == "toss.json" and not toss.frames.use_timestamps
    assert toss.frames[3].t == 3 / 1000


@pytest.mark.slow
def test_dropped_frames_stay_gaps_and_the_estimate_uses_the_real_times(tmp_path, render16):
    """Frames 12-19 dropped from a .cine: t keeps the gap, ω_N and ψ stay right (with
    t = index / fps the 8-frame jump would read as a faster spin)."""
    frames, truth = render16
    keep = [k for k in range(len(frames)) if not 12 <= k < 20]
    twelve = [to_bits(frames[k], 12) for k in keep]
    (tmp_path / "gap").mkdir()
    path = write_cine(tmp_path / "gap" / "t.cine", twelve, 1024.0, packing="packed12",
                      timestamps=[k / 1024.0 for k in keep])
    meta = toss_meta(truth).to_dict()
    meta.pop("fps")  # the camera's clock alone says when each frame was taken
    (tmp_path / "gap" / "toss.json").write_text(json.dumps(meta))
    toss = open_toss(path)
    assert toss.frames[12].t == pytest.approx(20 / 1024.0, abs=1e-9)
    assert any("1 gap(s)" in w for w in toss.warnings)
    a = analyse_toss(toss, load_pipeline("default"))
    assert a.ok, a.error
    rows = [m.t for m in a.measurements]
    assert rows[12] - rows[11] == pytest.approx(9 / 1024.0, abs=1e-9)
    # tolerances: those of the full 40-frame clip's estimate on this render (ω_N to 1 %)
    assert a.estimate.omega_n_rev_s == pytest.approx(truth["motion"]["omega_n_rev_s"], rel=0.01)
    assert abs(a.estimate.psi - truth["motion"]["psi"]) < 0.05


@pytest.mark.slow
def test_batch_finds_and_analyses_camera_files(tmp_path, render16, capsys):
    import csv

    frames, truth = render16
    twelve = [to_bits(f, 12) for f in frames]
    root = tmp_path / "root"
    (root / "mraw_toss").mkdir(parents=True)
    write_cine(root / "cine_toss.cine", twelve, 1024.0)
    write_mraw(root / "mraw_toss" / "rec.mraw", twelve, 1024)
    (root / "mraw_toss" / "toss.json").write_text(json.dumps(toss_meta(truth).to_dict()))
    before = sorted(p.relative_to(root).as_posix() for p in root.rglob("*"))
    assert main(["batch", str(root), "--out", str(tmp_path / "out"), "--no-plots", "-j", "1",
                 "-q"]) == 0
    with open(tmp_path / "out" / "tosses.csv", newline="") as fh:
        rows = {r["toss"]: r for r in csv.DictReader(fh)}
    assert set(rows) == {"cine_toss", "mraw_toss"}
    for r in rows.values():
        assert r["status"] == "ok" and abs(float(r["psi"]) - truth["motion"]["psi"]) < 0.05
    assert sorted(p.relative_to(root).as_posix() for p in root.rglob("*")) == before


def _box_chain(b: bytes, path: list[bytes], start: int = 0, end: int | None = None):
    """Offsets of the nested MP4 boxes named by ``path`` (ISO BMFF: u32 size, 4-char type)."""
    end = len(b) if end is None else end
    i = start
    while i < end:
        size, kind = struct.unpack_from(">I4s", b, i)
        if kind == path[0]:
            if len(path) == 1:
                return [i]
            inner = _box_chain(b, path[1:], i + 8, i + size)
            if inner:
                return [i, *inner]
        i += size
    return None


def _variable_rate_mp4(path: Path) -> list[float]:
    """A 10-frame mp4 whose frames 5-9 are twice as far apart as frames 0-5 (a phone's
    variable frame rate): OpenCV writes it at 240 fps, then its sample-time table (stts) is
    rewritten to 5 × 1/240 s and 5 × 1/120 s, and its durations to match. Returns the
    frames' times, s."""
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"mp4v"), 240.0, (32, 24), False)
    for k in range(10):
        writer.write(np.full((24, 32), 20 * k, np.uint8))
    writer.release()
    b = bytearray(path.read_bytes())
    mdhd = _box_chain(b, [b"moov", b"trak", b"mdia", b"mdhd"])[-1]
    mvhd = _box_chain(b, [b"moov", b"mvhd"])[-1]
    tkhd = _box_chain(b, [b"moov", b"trak", b"tkhd"])[-1]
    elst = _box_chain(b, [b"moov", b"trak", b"edts", b"elst"])[-1]
    media_scale = struct.unpack_from(">I", b, mdhd + 20)[0]
    movie_scale = struct.unpack_from(">I", b, mvhd + 20)[0]
    delta = media_scale // 240
    ticks = [0]
    for k in range(1, 10):
        ticks.append(ticks[-1] + (delta if k <= 5 else 2 * delta))
    duration = ticks[-1] + 2 * delta
    struct.pack_into(">I", b, mdhd + 24, duration)
    movie = round(duration * movie_scale / media_scale)
    for off in (mvhd + 24, tkhd + 28, elst + 16):  # movie, track and edit durations
        struct.pack_into(">I", b, off, movie)
    chain = _box_chain(b, [b"moov", b"trak", b"mdia", b"minf", b"stbl", b"stts"])
    new = struct.pack(">I4sIIIIII", 32, b"stts", 0, 2, 5, delta, 5, 2 * delta)
    old = struct.unpack_from(">I", b, chain[-1])[0]
    b[chain[-1]:chain[-1] + old] = new
    for off in chain[:-1]:  # the parents grow with it (mdat comes first: no offset moves)
        struct.pack_into(">I", b, off, struct.unpack_from(">I", b, off)[0] + len(new) - old)
    path.write_bytes(bytes(b))
    return [t / media_scale for t in ticks]


def test_variable_frame_rate_video_keeps_its_real_times(tmp_path):
    path = tmp_path / "phone.mp4"
    times = _variable_rate_mp4(path)
    video = VideoFile(path)
    assert len(video) == 10
    sequential = [(f.t, int(f.image[0, 0])) for f in video]
    # FFmpeg's times in ms as doubles: equal to the table's to 1e-9 s
    np.testing.assert_allclose([t for t, _ in sequential], times, rtol=0, atol=1e-9)
    # the frames in order (each written as grey 20·k; mp4v is lossy by a few levels)
    assert max(abs(g - 20 * k) for k, (_, g) in enumerate(sequential)) <= 4
    for k in (7, 2, 9, 5):  # random access keeps each frame's own time
        assert video[k].t == pytest.approx(times[k], abs=1e-9)
    np.testing.assert_allclose(video.scan_timestamps(), times, rtol=0, atol=1e-9)
    assert video.info()["frame_rate_timestamps"] == pytest.approx(240.0, rel=1e-6)
    toss = open_toss(path)  # no fps given: t is the video's own clock
    assert toss.frames[8].t == pytest.approx(times[8], abs=1e-9)
    assert toss.frames[8].t != pytest.approx(8 / toss.fps, abs=1e-4)
