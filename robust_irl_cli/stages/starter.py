"""``rirl init``: a starter config (and, for the patrol, a map_server map) written from the
package's data into a folder of the user's, so that nothing needs the repository."""

from __future__ import annotations

from importlib import resources
from pathlib import Path

from ..errors import UserError

STARTERS = {
    # domain -> (package file, name written)
    "patrol": (("patrol.yaml", "config.yaml"), ("hallway.yaml", "map.yaml"),
               ("hallway.pgm", "map.pgm")),
    "corridor": (("corridor.yaml", "config.yaml"),),
}


def write_starter(folder: str | Path, domain: str = "patrol", force: bool = False) -> list[Path]:
    """Write the ``domain``'s starter files into ``folder`` (created if missing); returns
    their paths. An existing file is kept unless ``force``: the call then writes nothing."""
    if domain not in STARTERS:
        raise UserError(f"rirl init: unknown domain {domain!r} (domains: "
                        f"{', '.join(STARTERS)})")
    folder = Path(folder)
    if folder.exists() and not folder.is_dir():
        raise UserError(f"{folder}: not a folder")
    files = [(resources.files("robust_irl_cli") / "starters" / src, folder / dst)
             for src, dst in STARTERS[domain]]
    existing = [str(dst) for _, dst in files if dst.exists()]
    if existing and not force:
        raise UserError(f"{existing[0]}: already exists; rirl init writes nothing over a "
                        "file (pass --force to replace it)")
    folder.mkdir(parents=True, exist_ok=True)
    for src, dst in files:
        data = src.read_bytes()
        if dst.name == "map.yaml":  # the image beside it is map.pgm
            data = data.replace(b"image: hallway.pgm", b"image: map.pgm")
        dst.write_bytes(data)
    return [dst for _, dst in files]
