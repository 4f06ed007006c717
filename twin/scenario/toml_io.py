"""Scenario TOML in and out: reading a file, and the resolved scenario as a TOML-ready dict."""

from __future__ import annotations

import copy
from pathlib import Path
from typing import Any

import tomllib

from twin.errors import ScenarioFileError
from twin.scenario.config import Scenario


def read_toml(path: str | Path) -> dict[str, Any]:
    """Parse a TOML file, turning every failure into ``ScenarioFileError``."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as error:
        raise ScenarioFileError(str(path), f"cannot read: {error.strerror or error}") from None
    except UnicodeDecodeError as error:
        raise ScenarioFileError(
            str(path), f"not UTF-8 text (byte {error.object[error.start]:#04x} at offset "
            f"{error.start}); TOML files are UTF-8"
        ) from None
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as error:
        raise ScenarioFileError(str(path), f"not valid TOML: {error}") from None


def scenario_to_dict(scenario: Scenario) -> dict[str, Any]:
    """The resolved scenario (every default and override filled in), ready for ``tomli_w``."""
    return copy.deepcopy(dict(scenario.resolved))
