"""Camera files: the real files in ../shared/real-camera-files, the packing, the test writers,
the registry, and bad camera files (issue 12).

The independent decodes here are written from the formats' documentation (the layouts in
docs/file-formats.md), with different code from the readers': bit unpacking through
``np.unpackbits``, headers through ``struct`` field by field.
"""

from __future__ import annotations

import json
import os
import struct
from pathlib import Path

import numpy as np
import pytest

from coinvision.cli import main
from coinvision.errors import InputError
from coinvision.ingest import readers
from coinvision.ingest.frames import timestamp_gaps, timestamp_rate
from coinvision.ingest.listing import CAMERA_SUFFIXES, FILE_TOSS_SUFFIXES, VIDEO_SUFFIXES
from coinvision.ingest.readers import open_file, spec_for
from coinvision.ingest.readers.packing import pack10, pack12, unpack10, unpack12
from coinvision.ingest.toss import find_tosses, open_toss
from coinvision.synth.camera_files import write_cine, write_mraw


def _camera_dir() -> Path | None:
    env = os.environ.get("COINVISION_CAMERA_FILES")
    repo = Path(__file__).resolve().parents[1]
    roots = [Path(env)] if env else []
    roots += [up / "shared" / "real-camera-files" for up in (repo.parent, repo.parent.parent)]
    return next((r for r in roots if (r / "cine_781.cine").is_file()), None)


REAL = _camera_dir()
needs_real = pytest.mark.skipif(REAL is None, reason="../shared/real-camera-files not found "
                                "(set COINVISION_CAMERA_FILES)")


def _snapshot(folder: Path) -> list[tuple[str, int, int]]:
    return sorted((p.name, p.stat().st_size, p.stat().st_mtime_ns) for p in folder.iterdir())


# -- independent decoders (from the format documentation) ---------------------------------


def _bits_msb_first(raw: bytes, width: int) -> np.ndarray:
    """Samples of ``width`` bits packed most-significant bit first."""
    bits = np.unpackbits(np.frombuffer(raw, dtype=np.uint8)).reshape(-1, width)
    return (bits.astype(np.uint32) @ (1 << np.arange(width - 1, -1, -1))).astype(np.uint16)


def _cine_frames(path: Path) -> tuple[list[np.ndarray], np.ndarray, dict[str, int]]:
    """All frames (rows top-down) and the time block (2**-32 s ticks) of a grey CINE."""
    b = path.read_bytes()
    count = struct.unpack_from("<I", b, 20)[0]
    off_bitmap, off_setup, off_offsets = struct.unpack_from("<III", b, 24)
    width, height = struct.unpack_from("<ii", b, off_bitmap + 4)
    bit_count = struct.unpack_from("<H", b, off_bitmap + 14)[0]
    comp = struct.unpack_from("<I", b, off_bitmap + 16)[0]
    setup_len = struct.unpack_from("<H", b, off_setup + 142)[0]
    pos, ticks = off_setup + setup_len, None
    while pos < off_offsets:
        size, tag = struct.unpack_from("<IH", b, pos)
        if tag == 1002:
            ticks = np.array(struct.unpack_from(f"<{count}Q", b, pos + 8), dtype=np.uint64)
        pos += size
    frames = []
    for k in range(count):
        ptr = struct.unpack_from("<Q", b, off_offsets + 8 * k)[0]
        ann = struct.unpack_from("<I", b, ptr)[0]
        n = width * abs(height)
        if comp == 1024:
            img = _bits_msb_first(b[ptr + ann:ptr + ann + n * 3 // 2], 12).reshape(-1, width)
        elif comp == 256:
            img = _bits_msb_first(b[ptr + ann:ptr + ann + n * 5 // 4], 10).reshape(-1, width)
        else:
            rows = np.frombuffer(b, dtype="<u2", count=n, offset=ptr + ann).reshape(-1, width)
            img = rows[::-1] if height > 0 else rows  # a BMP's rows: bottom-up if height > 0
        frames.append(img)
    return frames, ticks, {"width": width, "height": abs(height), "bits": bit_count,
                           "real_bpp": struct.unpack_from("<I", b, off_setup + 896)[0],
                           "frame_rate": struct.unpack_from("<I", b, off_setup + 768)[0]}


# -- the real files -----------------------------------------------------------------------

REAL_FILES = {
    # name: (format, frames, width, height, bit depth, header fps)
    "cine_781.cine": ("cine", 15, 256, 256, 12, 90000.0),
    "cine_legacy.cine": ("cine", 97, 128, 128, 14, 35087.0),
    "sample_norpix6.seq": ("seq", 6, 36, 32, 8, 10.0),
    "ball_12bit.mraw": ("mraw", 15, 384, 384, 12, 30000.0),
    "beam.mraw": ("mraw", 4, 1024, 80, 12, 50000.0 / 2500),
}


@needs_real
@pytest.mark.parametrize("name", sorted(REAL_FILES))
def test_real_file_opens_as_its_header_says(name, capsys):
    fmt, n, w, h, bits, fps = REAL_FILES[name]
    r = open_file(REAL / name)
    assert (len(r), r.frame_shape, r.bit_depth, r.header_fps) == (n, (h, w), bits, fps)
    frame = r[n - 1]
    assert frame.image.shape == (h, w) and frame.bit_depth == bits
    assert frame.image.dtype == (np.uint8 if bits == 8 else np.uint16)
    assert int(frame.image.max()) < (1 << bits)
    assert main(["info", str(REAL / name), "--json"]) == 0
    info = json.loads(capsys.readouterr().out)
    assert (info["format"], info["frames"], info["width"], info["height"], info["bit_depth"],
            info["frame_rate_header"]) == (fmt, n, w, h, bits, fps)
    assert (info["frame_rate_timestamps"] is None) == (fmt == "mraw")
    assert info["duration_s"] > 0


@needs_real
@pytest.mark.parametrize("name", ["cine_781.cine", "cine_legacy.cine"])
def test_cine_pixels_and_time_block_equal_an_independent_decode(name):
    frames, ticks, hdr = _cine_frames(REAL / name)
    r = open_file(REAL / name)
    for k in range(len(r)):
        np.testing.assert_array_equal(r[k].image, frames[k])
    # t from the time block, to its 2**-32 s resolution (float64 of a few-ms time: 1e-18 s)
    t = (ticks - ticks[0]).astype(np.float64) / 2.0**32
    np.testing.assert_allclose([f.t for f in r], t, rtol=0, atol=1e-15)
    assert hdr["real_bpp"] == r.bit_depth and hdr["frame_rate"] == r.header_fps


@needs_real
def test_cine_781_rows_are_top_down():
    """cine_781 films a bubble leaving a needle: the needle comes in at the bottom edge (the
    bubble rises from its tip). Rows stored bottom-up (positive height) must be turned."""
    img = open_file(REAL / "cine_781.cine")[0].image.astype(float)
    background = np.median(img)
    assert img[-1, 100:156].min() < 0.1 * background  # the needle crosses the bottom row
    assert img[0].min() > 0.9 * background  # nothing dark on the top row


@needs_real
def test_cine_781_time_block_says_9003_fps_not_the_header_90000():
    toss = open_toss(REAL / "cine_781.cine")
    ts = toss.frames.timestamps
    # measured from the file: the intervals are 111.07 µs and differ by at most 8 ticks of
    # 2**-32 s (1.9 ns): no gap, no jitter beyond the clock's steps
    assert np.ptp(np.diff(ts)) < 8.5 * 2.0**-32
    assert timestamp_rate(ts) == pytest.approx(9003.218, abs=0.01)
    assert toss.fps_source == "timestamps" and toss.fps == pytest.approx(9003.218, abs=0.01)
    assert [f.t for f in toss.frames] == list(ts)
    said = [w for w in toss.warnings if "90000 fps" in w and "9003.22 fps" in w]
    assert len(said) == 1 and str(REAL / "cine_781.cine") in said[0]
    assert toss.camera_file == {"format": "cine", "bit_depth": 12, "frame_rate_header": 90000.0,
                                "frame_rate_timestamps": pytest.approx(9003.218, abs=0.01),
                                "exposure_s": pytest.approx(9.6965e-6, rel=1e-4),
                                "model": "Phantom (camera version 25001, serial 20861)"}


@needs_real
@pytest.mark.parametrize("name", ["ball_12bit", "beam"])
def test_mraw_pixels_equal_an_independent_decode(name):
    raw = (REAL / f"{name}.mraw").read_bytes()
    r = open_file(REAL / f"{name}.mraw")
    h, w = r.frame_shape
    if name == "ball_12bit":  # 12-bit packed, most significant bits first
        frames = _bits_msb_first(raw, 12).reshape(-1, h, w)
    else:  # 16-bit little-endian words, 12 effective bits on the lower side
        frames = np.frombuffer(raw, dtype="<u2").reshape(-1, h, w)
    assert len(frames) == len(r)
    for k in range(len(r)):
        np.testing.assert_array_equal(r[k].image, frames[k])
    assert r.timestamps is None
    assert [f.t for f in r] == pytest.approx([k / r.header_fps for k in range(len(r))])


@needs_real
def test_mraw_rows_are_top_down():
    """ball_12bit: the textured floor is at the bottom, the bright background at the top."""
    img = open_file(REAL / "ball_12bit.mraw")[0].image.astype(float)
    assert img[-40:].std() > 100 * max(img[:40].std(), 1.0)


@needs_real
def test_seq_pixels_and_timestamps_equal_an_independent_decode():
    b = (REAL / "sample_norpix6.seq").read_bytes()
    w, h, _, _, nbytes = struct.unpack_from("<5I", b, 548)
    stride = struct.unpack_from("<I", b, 580)[0]
    r = open_file(REAL / "sample_norpix6.seq")
    us = []
    for k in range(len(r)):
        off = 8192 + k * stride
        np.testing.assert_array_equal(
            r[k].image, np.frombuffer(b, np.uint8, count=w * h, offset=off).reshape(h, w))
        s, ms, micro = struct.unpack_from("<IHH", b, off + nbytes)
        us.append(s * 10**6 + ms * 1000 + micro)
    np.testing.assert_allclose(r.timestamps, (np.array(us) - us[0]) * 1e-6, rtol=0, atol=1e-12)
    assert timestamp_rate(r.timestamps) == pytest.approx(30.30, abs=0.01)


@needs_real
def test_lone_cih_header_is_described(capsys):
    assert main(["info", str(REAL / "sample_60k_16bit.cih"), "--json"]) == 0
    info = json.loads(capsys.readouterr().out)
    assert (info["frames"], info["width"], info["height"], info["bit_depth"],
            info["frame_rate_header"], info["mraw"]) == (12, 896, 368, 12, 60000.0, None)
    assert info["exposure_s"] == pytest.approx(1 / 800000)


@needs_real
def test_real_files_are_never_written(tmp_path):
    before = _snapshot(REAL)
    assert main(["info", str(REAL / "ball_12bit.mraw")]) == 0
    open_toss(REAL / "cine_781.cine")
    assert _snapshot(REAL) == before


# -- packing and the writers --------------------------------------------------------------


def test_packing_by_hand_and_inverse(rng):
    assert unpack12(np.array([0xAB, 0xC1, 0x23], np.uint8)).tolist() == [0xABC, 0x123]
    assert pack12(np.array([0xABC, 0x123])).tolist() == [0xAB, 0xC1, 0x23]
    # 10-bit: 1111111111 0000000001 1000000000 0101010101 → 5 bytes
    bits = "1111111111" "0000000001" "1000000000" "0101010101"
    raw = np.array([int(bits[i:i + 8], 2) for i in range(0, 40, 8)], np.uint8)
    assert unpack10(raw).tolist() == [1023, 1, 512, 341]
    s12 = rng.integers(0, 4096, 600).astype(np.uint16)
    s10 = rng.integers(0, 1024, 600).astype(np.uint16)
    np.testing.assert_array_equal(unpack12(pack12(s12)), s12)
    np.testing.assert_array_equal(unpack10(pack10(s10)), s10)
    np.testing.assert_array_equal(_bits_msb_first(pack12(s12).tobytes(), 12), s12)


@pytest.mark.parametrize("packing", ["packed12", "packed10", "16"])
def test_cine_writer_round_trip(tmp_path, rng, packing):
    top = 1024 if packing == "packed10" else 4096
    frames = [rng.integers(0, top, (6, 8)).astype(np.uint16) for _ in range(4)]
    times = [0.0, 0.001, 0.002, 0.005]  # a gap: frames 3 and 4 were dropped
    path = write_cine(tmp_path / "a.cine", frames, 1000.0, packing=packing, timestamps=times)
    r = open_file(path)
    for k, f in enumerate(frames):
        np.testing.assert_array_equal(r[k].image, f)
    ind, _, _ = _cine_frames(path)
    np.testing.assert_array_equal(np.stack(ind), np.stack(frames))
    # 2**-32 s ticks: each time is within half a tick of what was written
    np.testing.assert_allclose(r.timestamps, times, rtol=0, atol=2.0**-32)
    assert timestamp_gaps(r.timestamps) == 1
    toss = open_toss(path)
    assert any("1 gap(s)" in w for w in toss.warnings)
    assert toss.frames[3].t == pytest.approx(0.005, abs=1e-9)


@pytest.mark.parametrize("container", [12, 16])
def test_mraw_writer_round_trip(tmp_path, rng, container):
    frames = [rng.integers(0, 4096, (6, 8)).astype(np.uint16) for _ in range(3)]
    mraw, _ = write_mraw(tmp_path / "a.mraw", frames, 2000, container=container)
    r = open_file(mraw)
    assert (len(r), r.bit_depth, r.header_fps, r.info()["model"]) == (
        3, 12, 2000.0, "coinvision renderer")
    for k, f in enumerate(frames):
        np.testing.assert_array_equal(r[k].image, f)


def test_registry_dispatch_and_suffixes():
    assert spec_for("x/A.CINE").target.endswith(":CineFile")
    assert spec_for("a.mraw").kind == "camera" and spec_for("a.png").kind == "image"
    assert spec_for("a.cihx") is None and spec_for("noext") is None
    assert CAMERA_SUFFIXES == {".cine", ".mraw", ".seq"}
    assert FILE_TOSS_SUFFIXES == VIDEO_SUFFIXES | CAMERA_SUFFIXES
    assert readers.suffixes("video") == VIDEO_SUFFIXES


def test_folder_holding_one_camera_file_is_a_toss(tmp_path, rng):
    folder = tmp_path / "toss7"
    folder.mkdir()
    write_mraw(folder / "rec.mraw", [rng.integers(0, 4096, (8, 8)).astype(np.uint16)] * 2,
               1000)
    (folder / "toss.json").write_text('{"notes": "x"}')
    toss = open_toss(folder)
    assert (toss.name, toss.source.name, toss.fps, toss.fps_source) == (
        "toss7", "rec.mraw", 1000.0, "header")
    assert toss.meta.notes == "x"
    found = find_tosses(tmp_path)
    assert [(s.name, s.path.name, s.kind) for s in found] == [("toss7", "rec.mraw", "video")]


# -- bad camera files ---------------------------------------------------------------------


def _cine(tmp_path: Path, rng: np.random.Generator) -> Path:
    frames = [rng.integers(0, 4096, (8, 8)).astype(np.uint16) for _ in range(3)]
    return write_cine(tmp_path / "in" / "t.cine", frames, 1000.0, packing="packed12")


def _patch(path: Path, offset: int, fmt: str, value: int) -> None:
    b = bytearray(path.read_bytes())
    struct.pack_into(fmt, b, offset, value)
    path.write_bytes(bytes(b))


def _bad_cine(kind: str, tmp_path: Path, rng: np.random.Generator) -> tuple[Path, str]:
    (tmp_path / "in").mkdir()
    p = _cine(tmp_path, rng)
    if kind == "truncated":
        p.write_bytes(p.read_bytes()[:-20])
        return p, "truncated"
    if kind == "lying size":  # the bitmap header says 16x8 px: 192 bytes an image, not 96
        _patch(p, 44 + 4, "<i", 16)
        return p, "bytes per image"
    if kind == "lying bit depth":  # RealBPP 8 for 12-bit samples (16-bit words)
        frames = [rng.integers(0, 4096, (8, 8)).astype(np.uint16) for _ in range(2)]
        p = write_cine(p, frames, 1000.0, packing="16")
        _patch(p, 84 + 896, "<I", 8)
        return p, "8-bit samples but frame 0 holds values up to"
    if kind == "jpeg":
        _patch(p, 4, "<H", 1)
        return p, "JPEG-compressed"
    if kind == "unknown compression":
        _patch(p, 44 + 16, "<I", 7)
        return p, "biCompression 7"
    raise AssertionError(kind)


def _bad_mraw(kind: str, tmp_path: Path, rng: np.random.Generator) -> tuple[Path, str]:
    (tmp_path / "in").mkdir()
    frames = [rng.integers(0, 4096, (8, 8)).astype(np.uint16) for _ in range(3)]
    mraw, cihx = write_mraw(tmp_path / "in" / "t.mraw", frames, 1000)
    if kind == "truncated":
        mraw.write_bytes(mraw.read_bytes()[:-7])
        return mraw, "truncated"
    if kind == "lying frames":
        cihx.write_text(cihx.read_text().replace("<totalFrame>3<", "<totalFrame>4<"))
        return mraw, "truncated"
    if kind == "lying bit depth":
        cihx.write_text(cihx.read_text().replace("<depth>12<", "<depth>8<"))
        return mraw, "8-bit samples but frame 0"
    if kind == "no header":
        cihx.unlink()
        return mraw, "no .cihx or .cih header"
    if kind == "unknown bits":
        cihx.write_text(cihx.read_text().replace("<bit>12<", "<bit>10<"))
        return mraw, "unsupported bit depth 10"
    raise AssertionError(kind)


CASES = [("cine", k) for k in ("truncated", "lying size", "lying bit depth", "jpeg",
                               "unknown compression")] + \
        [("mraw", k) for k in ("truncated", "lying frames", "lying bit depth", "no header",
                               "unknown bits")]


@pytest.mark.parametrize(("fmt", "kind"), CASES)
def test_bad_camera_file_is_one_line_exit_2(tmp_path, rng, capsys, fmt, kind):
    path, message = (_bad_cine if fmt == "cine" else _bad_mraw)(kind, tmp_path, rng)
    with pytest.raises(InputError) as exc:
        open_file(path)
    assert str(path) in str(exc.value) and message in str(exc.value)
    before = _snapshot(path.parent)
    for argv in ([str(path), "--out", str(tmp_path / "out"), "--no-plots"],
                 ["info", str(path)]):
        assert main(argv) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and str(path) in err[0] and message in err[0]
    assert _snapshot(path.parent) == before
    assert not (tmp_path / "out").exists()


def test_seq_truncated_and_not_a_seq(tmp_path):
    p = tmp_path / "x.seq"
    head = bytearray(8192)
    struct.pack_into("<I", head, 0, 0xFEED)
    struct.pack_into("<ii", head, 28, 5, 1024)
    struct.pack_into("<9I", head, 548, 8, 8, 8, 8, 64, 100, 3, 0, 128)
    p.write_bytes(bytes(head) + bytes(128 * 2))  # 2 of the 3 frames
    with pytest.raises(InputError, match="truncated"):
        open_file(p)
    p.write_bytes(b"\x00" * 9000)
    with pytest.raises(InputError, match="not a NorPix SEQ"):
        open_file(p)


def test_a_photron_header_stands_for_its_mraw(tmp_path, rng):
    mraw, cihx = write_mraw(tmp_path / "r.mraw", [rng.integers(0, 4096, (8, 8))] * 2, 500)
    assert open_toss(cihx).source == mraw
    mraw.unlink()
    with pytest.raises(InputError, match=r"without its \.mraw"):
        open_toss(cihx)
