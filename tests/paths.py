"""Paths and commands the tests name, built from this file rather than the working directory
or PATH."""

import os
import shlex
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
CONFIGS = ROOT / "configs"
DATA = ROOT / "data"
PIPELINES = ROOT / "pipelines"

# rirl as this interpreter runs it (never the `rirl` on PATH, which may be another install)
RIRL = [sys.executable, "-m", "robust_irl_cli"]


def sweep_env() -> dict[str, str]:
    """The environment for pipelines/*.sh: RIRL (see pipelines/common.sh) is :data:`RIRL`."""
    return {**os.environ, "RIRL": shlex.join(RIRL)}

# the bundled configs, as the CLI takes them
CORRIDOR_YAML = str(CONFIGS / "corridor.yaml")
PATROL_YAML = str(CONFIGS / "patrol.yaml")
