"""Where the repository's models and scenarios live."""

from __future__ import annotations

from pathlib import Path

REPO_ROOT = Path(__file__).resolve().parents[1]
MODELS_DIR = REPO_ROOT / "models"
KHEPERA_DIR = MODELS_DIR / "khepera4"
SCENE_XML = KHEPERA_DIR / "scene.xml"
SCENARIOS_DIR = REPO_ROOT / "scenarios"
DEFAULT_SCENARIO = SCENARIOS_DIR / "paper_multi_entry.toml"
LOGS_DIR = REPO_ROOT / "logs"
