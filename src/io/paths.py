"""The project's own folders."""

from __future__ import annotations

from pathlib import Path

# The repository (this package's parent) and its configuration folder (Hydra's config_path
# in src.train is "../conf").
PROJECT_ROOT = Path(__file__).resolve().parents[2]
CONF = PROJECT_ROOT / "conf"
