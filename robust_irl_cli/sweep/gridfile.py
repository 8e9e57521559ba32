"""Reading a grid file from disk: the YAML, the grids it includes, the configs it names.

``read_grid(path)`` returns the ``Grid`` and the text of every file it read (for the
sweep's records and its report page). Errors are ``GridError``: one line naming the file.
"""

from __future__ import annotations

import os
from pathlib import Path

from ..errors import ConfigError
from ..settings import read_yaml
from ..settings.safe_yaml import cut
from .grid import INCLUDE_KEYS, Grid, GridError, Part, _check_keys, parse_name, parse_part


def read_grid(path: str | Path) -> tuple[Grid, dict[str, str]]:
    """The grid in ``path`` (a grid, or one that ``include:``s others) and ``{file: text}``
    of the files read, in the order read. Every config a block names must exist."""
    path = Path(path)
    data, text = _read(path)
    texts = {str(path): text}
    if "include" not in data:
        part = parse_part(data, str(path), str(path.parent))
        _check_configs(part)
        return Grid(part.name, (part,)), texts
    _check_keys(data, INCLUDE_KEYS, str(path), "a grid that includes others")
    name = parse_name(data.get("name", path.stem), f"{path}: name")
    include = data["include"]
    if not isinstance(include, list) or not include or not all(
            isinstance(p, str) for p in include):
        raise GridError(f"{path}: include: expected a list of grid files")
    parts = []
    for i, item in enumerate(include):
        sub = Path(os.path.normpath(path.parent / os.path.expanduser(item)))
        if not sub.is_file():
            raise GridError(f"{path}: include[{i}]: {cut(item)}: grid file not found")
        sub_data, sub_text = _read(sub)
        if "include" in sub_data:
            raise GridError(f"{sub}: include: an included grid cannot include others")
        texts[str(sub)] = sub_text
        stem = parse_name(sub_data.get("name", sub.stem), f"{sub}: name")
        part = parse_part(sub_data, str(sub), str(sub.parent), folder=stem)
        _check_configs(part)
        parts.append(part)
    return Grid(name, tuple(parts)), texts


def _read(path: Path) -> tuple[dict, str]:
    """The file's mapping and its text; one-line errors for a missing or bad file."""
    if not path.is_file():
        raise GridError(f"{path}: grid file not found" if not path.exists()
                        else f"{path}: not a grid file")
    try:
        data = read_yaml(path)
    except ConfigError as exc:
        message = str(exc).replace("the top level must be a mapping of sections",
                                   "a grid file is a mapping (configs:, axes:, seeds:, ...)")
        raise GridError(message) from None
    return data, path.read_text(encoding="utf-8")


def _check_configs(part: Part) -> None:
    for i, block in enumerate(part.blocks):
        if not Path(block.config).is_file():
            raise GridError(f"{part.source}: configs[{i}]: {block.config}: config file not "
                            "found")
