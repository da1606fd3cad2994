"""Atomic writes leave either the old file or the new one, never a partial or a temp file."""

from __future__ import annotations

import json

import numpy as np
import pytest

from coinvision.ioutil import atomic_path, atomic_write_json, atomic_write_text, to_jsonable


def test_atomic_write_replaces(tmp_path):
    target = tmp_path / "out" / "a.txt"
    atomic_write_text(target, "one")
    atomic_write_text(target, "two")
    assert target.read_text() == "two"
    assert [p.name for p in target.parent.iterdir()] == ["a.txt"]


def test_failure_keeps_old_file_and_no_temp(tmp_path):
    target = tmp_path / "a.txt"
    target.write_text("old")
    with pytest.raises(RuntimeError), atomic_path(target) as tmp:
        tmp.write_text("half")
        raise RuntimeError("interrupted")
    assert target.read_text() == "old"
    assert [p.name for p in tmp_path.iterdir()] == ["a.txt"]


def test_json_is_strict(tmp_path):
    target = tmp_path / "s.json"
    atomic_write_json(target, {"x": float("nan"), "y": np.float32(1.5), "z": np.arange(2)})
    assert json.loads(target.read_text()) == {"x": None, "y": 1.5, "z": [0, 1]}
    assert to_jsonable([np.inf, np.bool_(False)]) == [None, False]


def test_files_are_readable_by_others(tmp_path):
    target = tmp_path / "r.txt"
    atomic_write_text(target, "x")
    assert target.stat().st_mode & 0o044 == 0o044
