"""What the cache holds, for ``rirl cache ls``, ``show`` and ``clear``.

An entry is ``<root>/<stage>/<key>/`` with its ``manifest.json`` (``stages.cache``). Its
listing says what it was computed from, read from the entry itself: an ingest's logs
(``meta.json``), a learn result's method and input (``result.json``), an attack outcome's
run, seed and method (``run.json``). Its age comes from the manifest's ``created``, or, for
entries made before that was recorded, from the manifest's mtime. Everything else
under a stage folder (dot-named temporaries of running or killed processes, damaged entries
moved aside, folders without a manifest) is a leftover: listed as a count, removed by
``clear`` unless a live process of this host still owns it.
"""

from __future__ import annotations

import datetime
import json
import os
import re
import shutil
import time
from pathlib import Path

from ..errors import UserError
from .cache import _HOST, MANIFEST, Cache, _alive

STAGES = ("ingest", "learn", "attack")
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
    return (entry / MANIFEST).stat().st_mtime


def _read_json(path: Path) -> dict:
    try:
        data = json.loads(path.read_text())
    except (OSError, ValueError):
        return {}
    return data if isinstance(data, dict) else {}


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
    size = sum(p.stat().st_size for p in entry.iterdir() if p.is_file())
    return {"stage": stage, "key": entry.name, "path": str(entry),
            "created": datetime.datetime.fromtimestamp(created, datetime.timezone.utc)
            .replace(microsecond=0).isoformat().replace("+00:00", "Z"),
            "age_seconds": round(max(0.0, now - created), 3), "size": size,
            "inputs": _inputs(stage, entry, manifest), "settings": manifest.get("config"),
            "seed": manifest.get("seed"), "version": manifest.get("version")}


def _stage_dirs(cache: Cache, stage: str | None) -> list[Path]:
    if not cache.root.is_dir():
        return []
    names = [stage] if stage else sorted(p.name for p in cache.root.iterdir() if p.is_dir()
                                         and not p.name.startswith("."))
    return [cache.root / n for n in names if (cache.root / n).is_dir()]


def entries(cache: Cache, stage: str | None = None) -> tuple[list[dict], list[Path]]:
    """The entries (by stage, newest first) and the leftovers under the stage folders."""
    check_stage(stage)
    now = time.time()
    found, leftovers = [], []
    for d in _stage_dirs(cache, stage):
        rows = []
        for p in sorted(d.iterdir()):
            info = None if p.name.startswith(".") or not p.is_dir() else describe(p, now)
            if info is None:
                leftovers.append(p)
            else:
                rows.append(info)
        found += sorted(rows, key=lambda r: r["age_seconds"])
    return found, leftovers


def find(cache: Cache, key: str) -> Path:
    """The entry whose key is ``key`` or starts with it (at least 4 characters), or whose
    directory is ``key``."""
    p = Path(key)
    if (p / MANIFEST).is_file():
        return p
    if len(key) < 4 or not re.fullmatch(r"[0-9a-fA-F]+", key):
        raise UserError(f"{key}: not a cache key (give at least 4 hex digits of one, as "
                        "rirl cache ls prints them, or an entry's directory)")
    hits = [d / k.name for d in _stage_dirs(cache, None) for k in d.iterdir()
            if k.name.startswith(key.lower()) and (k / MANIFEST).is_file()]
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
    info["files"] = {p.name: p.stat().st_size for p in sorted(entry.iterdir()) if p.is_file()}
    info["damaged_files"] = cache.verify(entry)
    info["packages"] = manifest.get("packages")
    info["git_commit"] = manifest.get("git_commit")
    info["input_keys"] = manifest.get("inputs")
    return info


def _owned_by_live_process(p: Path) -> bool:
    """A temporary ``.<key12>.<host>.<pid>.*`` whose process still runs on this host."""
    parts = p.name.split(".")
    if len(parts) < 4 or parts[2] != _HOST:
        return False
    try:
        pid = int(parts[3])
    except ValueError:
        return False
    return pid == os.getpid() or _alive(pid)


def clear(cache: Cache, stage: str | None = None, older_than: float | None = None,
          dry_run: bool = False) -> dict:
    """Remove the entries of ``stage`` (all stages: None) older than ``older_than`` seconds
    (any age: None), and, without an age limit, the leftovers no live process owns. Each
    entry is first renamed aside (atomically), so a reader never sees half of one."""
    found, leftovers = entries(cache, stage)
    chosen = [r for r in found if older_than is None or r["age_seconds"] >= older_than]
    junk = [] if older_than is not None else [p for p in leftovers
                                              if not _owned_by_live_process(p)]
    freed = sum(r["size"] for r in chosen)
    if not dry_run:
        for r in chosen:
            _remove(Path(r["path"]))
        for p in junk:
            _remove(p)
    return {"removed": chosen, "leftovers_removed": [str(p) for p in junk], "bytes": freed,
            "dry_run": dry_run, "kept": len(found) - len(chosen)}


def _remove(path: Path) -> None:
    aside = path.with_name(f".removed-{path.name[:12]}.{_HOST}.{os.getpid()}")
    try:
        os.replace(path, aside)
    except OSError:
        return  # already gone (another clear), or not ours to move
    if aside.is_dir():
        shutil.rmtree(aside, ignore_errors=True)
    else:
        aside.unlink(missing_ok=True)


def human_size(n: int) -> str:
    for unit in ("B", "KiB", "MiB", "GiB"):
        if n < 1024 or unit == "GiB":
            return f"{n:.0f} {unit}" if unit == "B" else f"{n:.1f} {unit}"
        n /= 1024
    return f"{n} B"
