"""``rirl init``: a starter config (and, for the patrol, a map_server map) written from the
package's data into a folder of the user's, so that nothing needs the repository.

Nothing is written through a symlink: a destination that is one, or an output folder that is
one, is refused. The folders init creates are made one at a time and each opened without
following a symlink (``O_NOFOLLOW``), so one planted meanwhile is refused too; each file is
written to a temporary beside it and renamed into place (``os.replace`` replaces a name, never
writes into what it points to or into a file it is hard-linked to)."""

from __future__ import annotations

import errno
import os
import secrets
from importlib import resources
from pathlib import Path

from ..errors import UserError, escape_key

STARTERS = {
    # domain -> (package file, name written)
    "patrol": (("patrol.yaml", "config.yaml"), ("hallway.yaml", "map.yaml"),
               ("hallway.pgm", "map.pgm")),
    "corridor": (("corridor.yaml", "config.yaml"),),
}
_NOFOLLOW = getattr(os, "O_NOFOLLOW", 0)
_DIRECTORY = getattr(os, "O_DIRECTORY", 0)


def _symlink(path: Path, what: str = "a symlink", folder: bool = True) -> UserError:
    hint = (f"name the folder it points to, {escape_key(os.path.realpath(path))}" if folder
            else "remove it, or write into another folder")
    return UserError(f"{escape_key(path)}: {what}; rirl init writes nothing through a "
                     f"symlink, with or without --force ({hint})")


def _open_folder(folder: Path) -> int:
    """A descriptor of ``folder``, its missing components created one at a time, each opened
    without following a symlink (an existing ``folder`` must not be one either; the folders
    above the first missing component are the user's own path and are followed)."""
    missing = []
    here = folder
    while not os.path.lexists(here) and here != here.parent:
        missing.append(here.name)
        here = here.parent
    if not missing and os.path.islink(folder):
        raise _symlink(folder)
    fd = os.open(here, os.O_RDONLY | _DIRECTORY | (0 if missing else _NOFOLLOW))
    try:
        for name in reversed(missing):
            here = here / name
            try:
                os.mkdir(name, 0o777, dir_fd=fd)
            except FileExistsError:
                pass  # made meanwhile: opened below, never through a symlink
            if os.path.islink(here):
                raise _symlink(here, "became a symlink while rirl init made it")
            sub = os.open(name, os.O_RDONLY | _DIRECTORY | _NOFOLLOW, dir_fd=fd)
            os.close(fd)
            fd = sub
    except BaseException:
        os.close(fd)
        raise
    return fd


def _write(fd: int, name: str, data: bytes) -> None:
    """Write ``name`` in the folder ``fd``: a temporary (``O_EXCL``, ``O_NOFOLLOW``, mode
    ``0666 & ~umask``) renamed into place."""
    tmp = f".{name}.{secrets.token_hex(4)}.tmp"
    out = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL | _NOFOLLOW, 0o666, dir_fd=fd)
    try:
        with os.fdopen(out, "wb") as fh:
            fh.write(data)
        os.replace(tmp, name, src_dir_fd=fd, dst_dir_fd=fd)
    except BaseException:
        try:
            os.unlink(tmp, dir_fd=fd)
        except OSError:
            pass
        raise


def _data(src, dst: Path) -> bytes:
    data = src.read_bytes()
    if Path(dst).name == "map.yaml":  # the image beside it is map.pgm
        data = data.replace(b"image: hallway.pgm", b"image: map.pgm")
    return data


def write_starter(folder: str | Path, domain: str = "patrol", force: bool = False) -> list[Path]:
    """Write the ``domain``'s starter files into ``folder`` (created if missing); returns
    their paths. An existing file is kept unless ``force``: the call then writes nothing. A
    destination or ``folder`` that is a symlink is refused (``UserError``), ``force`` or not;
    so is an OS error (the path and the system's reason)."""
    if domain not in STARTERS:
        raise UserError(f"rirl init: unknown domain {domain!r} (domains: "
                        f"{', '.join(STARTERS)})")
    folder = Path(folder)
    check_destinations(folder, [dst for _, dst in STARTERS[domain]], force)
    files = [(dst, _data(resources.files("robust_irl_cli") / "starters" / src, folder / dst))
             for src, dst in STARTERS[domain]]
    return write_files(folder, files, force)


def check_destinations(folder: str | Path, names: list[str], force: bool = False) -> None:
    """Refuse (``UserError``) to write ``names`` into ``folder``: a ``folder`` that is a
    symlink or not a folder, a destination that is a symlink, or (unless ``force``) one that
    exists."""
    folder = Path(folder)
    if os.path.islink(folder):
        raise _symlink(folder)
    if folder.exists() and not folder.is_dir():
        raise UserError(f"{escape_key(folder)}: not a folder")
    for name in names:
        if os.path.islink(folder / name):
            raise _symlink(folder / name, folder=False)
    existing = [str(folder / name) for name in names if os.path.lexists(folder / name)]
    if existing and not force:
        raise UserError(f"{escape_key(existing[0])}: already exists; rirl init writes nothing "
                        "over a file (pass --force to replace it)")


def write_files(folder: str | Path, files: list[tuple[str, bytes]], force: bool = False
                ) -> list[Path]:
    """Write ``files`` (name, contents) into ``folder`` (created if missing) under the rules
    of the module docstring and :func:`check_destinations`; returns their paths."""
    folder = Path(folder)
    check_destinations(folder, [name for name, _ in files], force)
    try:
        fd = _open_folder(folder)
        try:
            for name, data in files:
                _write(fd, name, data)
        finally:
            os.close(fd)
    except OSError as exc:
        if exc.errno == errno.ELOOP:  # a symlink planted after the checks, met by O_NOFOLLOW
            raise _symlink(folder, "a symlink appeared in it while rirl init wrote") from None
        raise UserError(f"{escape_key(folder)}: {exc.strerror or exc}") from None
    return [folder / name for name, _ in files]
