"""Named pipeline configurations: ``--pipeline NAME|FILE``.

A pipeline is a TOML file (``pipelines/default.toml``, ``pipelines/paper2007.toml``): a
``name``, a ``description`` and one table per stage whose keys are passed to that stage's
config dataclass (``[measure]``, ``[normals]``, ``[signs]``, ``[estimate]``). A NAME is looked
up among the installed pipelines; anything containing a path separator or ending in ``.toml``
is read as a file.
"""

from __future__ import annotations

import sys
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

from coinvision.errors import InputError

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

STAGES = ("measure", "normals", "signs", "estimate")


@dataclass(frozen=True)
class PipelineConfig:
    """A pipeline: its name, where it came from, and the keyword arguments of each stage."""

    name: str
    description: str = ""
    source: str = ""
    measure: dict[str, Any] = field(default_factory=dict)
    normals: dict[str, Any] = field(default_factory=dict)
    signs: dict[str, Any] = field(default_factory=dict)
    estimate: dict[str, Any] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        """The pipeline as recorded in summary.json."""
        return {"name": self.name, "source": self.source, "description": self.description,
                **{stage: dict(getattr(self, stage)) for stage in STAGES}}


def _pipelines_root() -> Any:
    """The folder of the named pipelines: installed as ``coinvision._pipelines``, or, when the
    package is imported from a source checkout, the checkout's top-level ``pipelines/``."""
    try:
        return resources.files("coinvision._pipelines")
    except ModuleNotFoundError:
        return Path(__file__).resolve().parent.parent / "pipelines"


def available_pipelines() -> list[str]:
    """Names of the installed pipelines."""
    return sorted(p.name[:-5] for p in _pipelines_root().iterdir() if p.name.endswith(".toml"))


def load_pipeline(name_or_path: str | Path = "default") -> PipelineConfig:
    """Load a pipeline by installed name or from a TOML file.

    Raises
    ------
    InputError
        Unknown name, unreadable or invalid file, or a table that is not a stage.
    """
    text_path = str(name_or_path)
    if isinstance(name_or_path, Path) or "/" in text_path or text_path.endswith(".toml"):
        path = Path(name_or_path)
        if not path.is_file():
            raise InputError(f"{path}: pipeline file does not exist")
        try:
            text = path.read_text(encoding="utf-8")
        except (OSError, UnicodeDecodeError) as exc:
            raise InputError(f"{path}: cannot read pipeline file: {exc}") from None
        source = str(path)
    else:
        names = available_pipelines()
        if text_path not in names:
            raise InputError(f"unknown pipeline {text_path!r} (available: {', '.join(names)}; "
                             "or give a .toml file)")
        resource = _pipelines_root().joinpath(f"{text_path}.toml")
        text = resource.read_text(encoding="utf-8")
        source = f"builtin:{text_path}"
    try:
        raw = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise InputError(f"{source}: invalid TOML: {exc}") from None
    unknown = set(raw) - {"name", "description", *STAGES}
    if unknown:
        raise InputError(f"{source}: unknown key(s) {', '.join(sorted(unknown))} "
                         f"(expected name, description and tables {', '.join(STAGES)})")
    for stage in STAGES:
        if not isinstance(raw.get(stage, {}), dict):
            raise InputError(f"{source}: [{stage}] must be a table")
    name = raw.get("name") or Path(text_path).stem
    return PipelineConfig(name=str(name), description=str(raw.get("description", "")),
                          source=source, **{s: dict(raw.get(s, {})) for s in STAGES})


def build_stage_config(cls: type, kwargs: dict[str, Any], *, stage: str, source: str) -> Any:
    """Instantiate a stage's config dataclass, turning bad keys into an InputError."""
    try:
        return cls(**kwargs)
    except (TypeError, ValueError) as exc:
        raise InputError(f"{source}: [{stage}]: {exc}") from None
