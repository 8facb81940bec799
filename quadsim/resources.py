"""Package data: the MJCF models and the shipped scenarios, found with importlib.resources.

In the wheel they are the subpackages ``quadsim.models`` and ``quadsim.scenarios``; in a
source checkout (an editable install) the same names map onto the repository's
``models/`` and ``scenarios/`` folders.  Nothing here depends on the working folder.
"""

from __future__ import annotations

import importlib.resources
from pathlib import Path

MODELS_PREFIX = "models/"


def models_dir() -> Path:
    """Folder of the shipped MJCF models (``paper_quad/``, ``arena.xml``, …)."""
    return Path(str(importlib.resources.files("quadsim.models")))


def scenarios_dir() -> Path:
    """Folder of the shipped scenarios."""
    return Path(str(importlib.resources.files("quadsim.scenarios")))


def arena_path() -> Path:
    """The arena every team is composed into (floor, light, cameras)."""
    return models_dir() / "arena.xml"


def resolve_model_path(name: str | Path, base_dir: Path | None = None) -> Path:
    """Where an airframe file named in a scenario is.

    An absolute path is taken as it is.  A relative one is looked up in the scenario
    file's folder (``base_dir``) first, then the working folder for a scenario built
    from a dict, then among the shipped models (``models/paper_quad/paper_quad.xml`` or
    ``paper_quad/paper_quad.xml``).  If none exists, the first candidate is returned, so
    the error names the place a user would look.
    """
    path = Path(name)
    if path.is_absolute():
        return path
    first = (base_dir / path) if base_dir is not None else (Path.cwd() / path)
    if first.is_file():
        return first
    text = path.as_posix()
    shipped = models_dir() / (text[len(MODELS_PREFIX) :] if text.startswith(MODELS_PREFIX) else text)
    return shipped if shipped.is_file() else first


def portable_model_name(path: Path) -> str:
    """``models/<rel>`` for a shipped model (loads anywhere), else the absolute path."""
    path = Path(path).resolve()
    try:
        return MODELS_PREFIX + path.relative_to(models_dir().resolve()).as_posix()
    except ValueError:
        return str(path)


def shipped_scenario_names() -> list[str]:
    """Names of the shipped scenarios (file stems), sorted."""
    return sorted(p.stem for p in scenarios_dir().glob("*.yaml"))


def shipped_scenario(name: str) -> Path | None:
    """The shipped scenario called ``name`` (with or without ``.yaml``), or None."""
    stem = name[:-5] if name.endswith(".yaml") else name
    if "/" in stem or "\\" in stem:
        return None
    path = scenarios_dir() / f"{stem}.yaml"
    return path if path.is_file() else None
