"""Named pipeline configurations load by name or path; bad files give one-line InputErrors."""

from __future__ import annotations

import pytest

from coinvision.errors import InputError
from coinvision.pipeline_config import available_pipelines, load_pipeline


def test_builtin_pipelines_are_installed():
    assert {"default", "paper2007"} <= set(available_pipelines())


@pytest.mark.parametrize("name", ["default", "paper2007"])
def test_load_by_name(name):
    cfg = load_pipeline(name)
    assert cfg.name == name and cfg.description
    assert cfg.source == f"builtin:{name}"


def test_paper2007_makes_the_papers_choices():
    cfg = load_pipeline("paper2007")
    assert cfg.measure["subpixel"] is False and cfg.measure["fit_method"] == "direct"
    assert cfg.signs["method"] == "paper2007"


def test_load_from_file(tmp_path):
    path = tmp_path / "mine.toml"
    path.write_text('name = "mine"\n[measure]\nsubpixel = true\n')
    cfg = load_pipeline(str(path))
    assert cfg.name == "mine" and cfg.measure == {"subpixel": True}


@pytest.mark.parametrize("text, message", [
    ("[measure\n", "invalid TOML"),
    ("colour = 3\n", "unknown key"),
    ("measure = 3\n", "must be a table"),
])
def test_bad_files(tmp_path, text, message):
    path = tmp_path / "bad.toml"
    path.write_text(text)
    with pytest.raises(InputError, match=message):
        load_pipeline(path)


def test_unknown_name():
    with pytest.raises(InputError, match="unknown pipeline"):
        load_pipeline("nonesuch")


def test_missing_file(tmp_path):
    with pytest.raises(InputError, match="does not exist"):
        load_pipeline(tmp_path / "nope.toml")
