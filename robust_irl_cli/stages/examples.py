"""The bundled examples, wherever the package is installed: their configs (package data,
the repository's ``configs/``) and their logs, simulated on first use into the cache
(the simulator writes the same bytes for the same config and seed, so the log is the
repository's ``data/<name>.mcap``: a test checks it)."""

from __future__ import annotations

from importlib import resources
from pathlib import Path

from ..errors import UserError
from .cache import Cache

EXAMPLES = {"patrol": 11, "patrol_noisy": 11, "corridor": 12}
"""Each bundled example's log seed (``data/README.md``'s commands); 200 epochs each."""
EPOCHS = 200


def example_config(name: str) -> Path:
    """The path of a bundled config (``patrol``, ``patrol_noisy`` or ``corridor``)."""
    _check(name)
    path = resources.files("robust_irl_cli") / "configs" / f"{name}.yaml"
    return Path(str(path))


def example_log(name: str, cache_dir: str | Path | None = None) -> Path:
    """The bundled example's log: written into ``<cache>/examples/`` by the simulator the
    first time (``cache_dir``: default ``$RIRL_CACHE_DIR``, else ``./.rirl-cache``), then
    reused. Returns its path."""
    from .. import __version__
    from ..logs.simulate import write_log
    from .inputs import load_with_map

    _check(name)
    root = Cache(cache_dir).root if cache_dir is not None else Cache().root
    out = root / "examples" / f"{name}-{__version__}.mcap"
    if not out.is_file():
        out.parent.mkdir(parents=True, exist_ok=True)
        write_log(load_with_map(example_config(name)), EXAMPLES[name], out, EPOCHS)
    return out


def _check(name: str) -> None:
    if name not in EXAMPLES:
        raise UserError(f"no bundled example {name!r} (examples: {', '.join(EXAMPLES)})")
