"""What the cache holds, for ``rirl cache ls``, ``show`` and ``clear``.

An entry is ``<root>/<stage>/<key>/`` with its ``manifest.json`` (``stages.cache``). Its
listing says what it was computed from, read from the entry itself: an ingest's logs
(``meta.json``), a learn result's method and input (``result.json``), an attack outcome's
run, seed and method (``run.json``). Its age comes from the manifest's ``created``, or, for
entries made before that was recorded, from the manifest's mtime. The cache's other paths in a
stage folder (dot-named temporaries of running or killed processes, damaged entries moved
aside, entries whose manifest does not read) are leftovers: listed as a count, removed by
``clear`` unless a live process of this host still owns it. Anything else (another name, a
symlink) is not the cache's: never removed, never followed, reported as left alone.

``clear`` requires the root's ``CACHEDIR.TAG`` (``stages.cache``); a root without one is a
cache of an older release only when it holds nothing but the cache's layout, and is then
tagged; else ``clear`` refuses it and says how to tag it.
"""

from __future__ import annotations

import datetime
import json
import os
import re
import shutil
import time
from pathlib import Path
from typing import NamedTuple

from ..errors import UserError
from .cache import (
    _HOST,
    MANIFEST,
    REMOVING,
    STAGES,
    TAG,
    TAG_SIGNATURE,
    WRITING,
    Cache,
    _alive,
    first_foreign,
    in_root,
    in_stage,
    real_dir,
    real_file,
    tagged,
    write_tag,
)

_AGE = re.compile(r"\s*(\d+(?:\.\d*)?)\s*([smhdw]?)\s*")
_UNITS = {"": 1, "s": 1, "m": 60, "h": 3600, "d": 86400, "w": 7 * 86400}


def parse_age(text: str) -> float:
    """``"7d"`` -> seconds; units s, m, h, d, w (none: seconds)."""
    m = _AGE.fullmatch(text or "")
    if not m:
        raise UserError(f"--older-than: expected a number and a unit (s, m, h, d, w) such as "
                        f"7d or 12h, got {text!r}")
    return float(m.group(1)) * _UNITS[m.group(2)]


def check_stage(stage: str | None) -> None:
    if stage is not None and stage not in STAGES:
        raise UserError(f"--stage: expected one of {', '.join(STAGES)}, got {stage!r}")


def _created(entry: Path, manifest: dict) -> float:
    """The entry's creation time (seconds since the epoch)."""
    text = manifest.get("created")
    if isinstance(text, str):
        try:
            return datetime.datetime.fromisoformat(text.replace("Z", "+00:00")).timestamp()
        except ValueError:
            pass
    return os.lstat(entry / MANIFEST).st_mtime


def _read_json(path: Path) -> dict:
    """A JSON object read from the regular file ``path`` (never through a symlink); {} when
    it is not one or does not parse."""
    if not real_file(path):
        return {}
    try:
        fd = os.open(path, os.O_RDONLY | getattr(os, "O_NOFOLLOW", 0))
        with os.fdopen(fd, "rb") as fh:
            data = json.loads(fh.read())
    except (OSError, ValueError):
        return {}
    return data if isinstance(data, dict) else {}


def printable(text) -> str:
    """``text`` for one line of a terminal: each character that is not printable (a newline,
    an escape, a tab) written as Python's ``repr`` writes it (``\\n``, ``\\x1b``, ``\\t``)."""
    return "".join(c if c.isprintable() else repr(c)[1:-1] for c in str(text))


def _files(entry: Path) -> list[Path]:
    """An entry's regular files (a symlink in it is not followed)."""
    return [p for p in sorted(entry.iterdir()) if real_file(p)]


def _inputs(stage: str, entry: Path, manifest: dict) -> dict:
    """What an entry was computed from, as far as it records it."""
    config = manifest.get("config") if isinstance(manifest.get("config"), dict) else {}
    if stage == "ingest":
        srcs = _read_json(entry / "meta.json").get("sources") or []
        return {"logs": [s.get("path") for s in srcs if isinstance(s, dict)]}
    if stage == "learn":
        res = _read_json(entry / "result.json")
        return {"method": res.get("method", config.get("method")), "input": res.get("input"),
                "ingest_entry": (manifest.get("inputs") or [None])[0]}
    if stage == "attack":
        run = _read_json(entry / "run.json")
        return {"method": run.get("method", config.get("method")), "run": run.get("run"),
                "seed": run.get("seed")}
    return {"inputs": manifest.get("inputs")}


def describe(entry: Path, now: float | None = None) -> dict | None:
    """One entry's listing (None when ``entry`` is not an entry: no readable manifest)."""
    manifest = _read_json(entry / MANIFEST)
    if not manifest:
        return None
    now = time.time() if now is None else now
    stage = entry.parent.name
    created = _created(entry, manifest)
    size = sum(os.lstat(p).st_size for p in _files(entry))
    return {"stage": stage, "key": entry.name, "path": str(entry),
            "created": datetime.datetime.fromtimestamp(created, datetime.timezone.utc)
            .replace(microsecond=0).isoformat().replace("+00:00", "Z"),
            "age_seconds": round(max(0.0, now - created), 3), "size": size,
            "inputs": _inputs(stage, entry, manifest), "settings": manifest.get("config"),
            "seed": manifest.get("seed"), "version": manifest.get("version")}


class Survey(NamedTuple):
    """What a cache root holds (``survey``)."""

    entries: list[dict]  # by stage, each stage's newest first
    leftovers: list[Path]  # the cache's temporaries, entries whose manifest does not read
    foreign: list[Path]  # not the cache's (symlinks included): never removed nor followed


def _root_children(cache: Cache, stage: str | None) -> list[Path]:
    root = cache.root
    if not root.is_dir():
        return []
    if stage:
        return [root / stage] if os.path.lexists(root / stage) else []
    return sorted(root.iterdir())


def _survey_stage(folder: Path, now: float, out: Survey) -> None:
    rows = []
    for p in sorted(folder.iterdir()):
        kind = in_stage(p)
        info = describe(p, now) if kind == "entry" else None
        if info is not None:
            rows.append(info)
        elif kind in ("entry", "temporary"):
            out.leftovers.append(p)
        else:
            out.foreign.append(p)
    out.entries.extend(sorted(rows, key=lambda r: r["age_seconds"]))


def survey(cache: Cache, stage: str | None = None) -> Survey:
    """The entries, leftovers and paths not the cache's of ``stage`` (every stage: None; then
    also the root's own children that are not the cache's). No symlink is followed."""
    check_stage(stage)
    now = time.time()
    out = Survey([], [], [])
    for child in _root_children(cache, stage):
        kind = in_root(child)
        if kind == "stage":
            _survey_stage(child, now, out)
        elif kind in ("link", "foreign"):
            out.foreign.append(child)
    return out


def entries(cache: Cache, stage: str | None = None) -> tuple[list[dict], list[Path]]:
    """The entries (by stage, newest first) and the leftovers under the stage folders."""
    found = survey(cache, stage)
    return found.entries, found.leftovers


def find(cache: Cache, key: str) -> Path:
    """The entry whose key is ``key`` or starts with it (at least 4 characters), or whose
    directory is ``key``."""
    p = Path(key)
    if (p / MANIFEST).is_file():
        return p
    if len(key) < 4 or not re.fullmatch(r"[0-9a-fA-F]+", key):
        raise UserError(f"{key}: not a cache key (give at least 4 hex digits of one, as "
                        "rirl cache ls prints them, or an entry's directory)")
    stages = [d for d in _root_children(cache, None) if in_root(d) == "stage"]
    hits = [k for d in stages for k in sorted(d.iterdir())
            if k.name.startswith(key.lower()) and in_stage(k) == "entry"]
    if not hits:
        raise UserError(f"{key}: no such entry in the cache {cache.root}")
    if len(hits) > 1:
        raise UserError(f"{key}: {len(hits)} entries start with it "
                        f"({', '.join(f'{h.parent.name}/{h.name[:12]}' for h in hits[:4])}); "
                        "give more of the key")
    return hits[0]


def show(cache: Cache, key: str) -> dict:
    """One entry in full: its listing, its manifest, its files and whether they are intact."""
    entry = find(cache, key)
    info = describe(entry)
    manifest = cache.manifest(entry)
    info["files"] = {p.name: os.lstat(p).st_size for p in _files(entry)}
    info["damaged_files"] = cache.verify(entry)
    info["packages"] = manifest.get("packages")
    info["git_commit"] = manifest.get("git_commit")
    info["input_keys"] = manifest.get("inputs")
    return info


def _owned_by_live_process(p: Path) -> bool:
    """A temporary ``.<key12>.<host>.<pid>.*`` (or ``.removed-<key>.<host>.<pid>``) whose
    process still runs on this host."""
    m = WRITING.fullmatch(p.name) or REMOVING.fullmatch(p.name)
    if not m or m["host"] != _HOST:
        return False
    pid = int(m["pid"])
    return pid == os.getpid() or _alive(pid)


def shown(path) -> str:
    """A path for a one-line message (control characters escaped)."""
    return printable(path)


def check_is_cache(cache: Cache, write: bool = True) -> bool:
    """Raise ``UserError`` unless the root is a cache: it carries ``CACHEDIR.TAG``, or holds
    nothing but the cache's layout (an older release's cache: then it is tagged, with
    ``write``, and True returned). A root that does not exist holds nothing to clear."""
    root = cache.root
    if not os.path.lexists(root):
        return False
    if not root.is_dir():
        raise UserError(f"{shown(root)}: not a folder, so not a rirl cache; rirl cache clear "
                        "removes nothing from it")
    if tagged(root):
        return False
    stray = first_foreign(root)
    if stray is not None:
        raise UserError(f"{shown(root)}: not a rirl cache (no {TAG}, and {shown(stray)} is not "
                        "one of the cache's files); rirl cache clear removes nothing from it. "
                        f"If it is a cache of an older rirl, mark it: printf '{TAG_SIGNATURE}\\n' "
                        f"> {shown(root / TAG)}")
    if write:
        write_tag(root)
    return True


def clear(cache: Cache, stage: str | None = None, older_than: float | None = None,
          dry_run: bool = False) -> dict:
    """Remove the entries of ``stage`` (all stages: None) older than ``older_than`` seconds
    (any age: None), and, without an age limit, the leftovers no live process owns. Each
    entry is first renamed aside (atomically), so a reader never sees half of one. Refuses a
    root that is not a cache (``check_is_cache``); removes nothing that is not of the cache's
    layout, and follows no symlink (those paths are returned as ``left_alone``)."""
    adopted = check_is_cache(cache, write=not dry_run)
    found = survey(cache, stage)
    chosen = [r for r in found.entries if older_than is None or r["age_seconds"] >= older_than]
    junk = [] if older_than is not None else [p for p in found.leftovers
                                              if not _owned_by_live_process(p)]
    freed = sum(r["size"] for r in chosen)
    if not dry_run:
        for r in chosen:
            _remove_entry(Path(r["path"]))
        for p in junk:
            _remove_leftover(p)
    return {"removed": chosen, "leftovers_removed": [str(p) for p in junk], "bytes": freed,
            "dry_run": dry_run, "kept": len(found.entries) - len(chosen),
            "left_alone": [str(p) for p in found.foreign], "adopted": adopted}


def _remove_entry(path: Path) -> None:
    """Rename the entry aside (atomically), then remove it; a symlink swapped in for it in
    between is put back, not followed."""
    aside = path.with_name(f".removed-{path.name}.{_HOST}.{os.getpid()}")
    try:
        os.replace(path, aside)
    except OSError:
        return  # already gone (another clear), or not ours to move
    if real_dir(aside):
        shutil.rmtree(aside, ignore_errors=True)
    else:
        try:
            os.replace(aside, path)
        except OSError:
            pass


def _remove_leftover(path: Path) -> None:
    """Remove a temporary of the cache (``shutil.rmtree`` neither follows nor removes a
    symlink, and walks by file descriptors, so a link swapped in is not followed either)."""
    if real_dir(path):
        shutil.rmtree(path, ignore_errors=True)


def human_size(n: int) -> str:
    for unit in ("B", "KiB", "MiB", "GiB"):
        if n < 1024 or unit == "GiB":
            return f"{n:.0f} {unit}" if unit == "B" else f"{n:.1f} {unit}"
        n /= 1024
    return f"{n} B"
