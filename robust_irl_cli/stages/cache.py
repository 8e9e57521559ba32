"""A content-addressed cache of stage artifacts (docs/design.md, "Artifacts and cache").

An entry lives in ``<root>/<stage>/<key>/``; its key is the SHA-256 of the canonical JSON
of ``{stage, version, config, seed, inputs}``: the stage's name, its code version (derived
from the source of every module it imports: ``stages.source.code_version``), the typed
settings the stage receives, the seed, and the hashes of its inputs (file contents for
logs, keys for upstream entries). Package versions and the git commit go into the
entry's ``manifest.json``, not into the key.

Writing: the stage writes its files into a fresh temporary directory beside the entry,
then ``manifest.json`` (the key's parts and each file's SHA-256) is written last and
the directory renamed into place (with the modes of normally created files and folders,
``0644`` and ``0755`` under the usual umask). The manifest also records when the entry
was made (``created``, UTC; ``rirl cache ls`` takes an older entry's age from its
manifest's mtime). An entry without ``manifest.json`` does not exist; when two processes
compute the same entry, the first rename wins and the other's copy is discarded, so an
entry is never half written. A killed process leaves only its dot-named
temporary (``.<key12>.<host>.<pid>.*``), which the next computation of that key removes.

Reading: :meth:`Cache.lookup` checks every file of an entry against the SHA-256 in its
manifest. An entry whose files were edited, truncated or removed (or whose manifest does
not parse) is not trusted: it is moved out of the way with a warning on stderr and
``lookup`` answers None, so the stage recomputes it.

Root: ``--cache-dir``, else ``$RIRL_CACHE_DIR``, else ``.rirl-cache`` in the working
directory. The cache marks a root it creates with ``CACHEDIR.TAG`` (the Cache Directory
Tagging spec, https://bford.info/cachedir/), which ``rirl cache clear`` requires; a root made
before that is tagged on its next use only when it holds nothing but the cache's own layout
(:func:`first_foreign`).

Layout (what the cache made, and all that ``clear`` ever removes): in a stage folder
(``ingest``, ``learn``, ``attack``), entries ``<key>/`` (64 hex digits, with a
``manifest.json``) and temporaries: ``.<key12>.<host>.<pid>.*`` (being written),
``.damaged-<key12>.*`` and ``.old-<key12>.*`` (moved aside), ``.removed-<key>.<host>.<pid>``
(being removed by ``clear``). A symlink is never part of the layout, nor followed.
"""

from __future__ import annotations

import hashlib
import json
import os
import re
import shutil
import stat
import subprocess
import sys
import tempfile
from collections.abc import Callable
from importlib import metadata as importlib_metadata
from pathlib import Path
from typing import Any, NamedTuple

from ..errors import UserError
from ..hashing import sha256_file

MANIFEST = "manifest.json"
ENV_VAR = "RIRL_CACHE_DIR"
PACKAGES = ("robust-irl", "numpy", "scipy", "pandas", "mcap", "mcap-ros2-support")
STAGES = ("ingest", "learn", "attack")
EXAMPLES_DIR = "examples"  # stages.examples' simulated example logs (<name>-<version>.mcap)
TAG = "CACHEDIR.TAG"
TAG_SIGNATURE = "Signature: 8a477f597d28d172789f06886806bc55"
_TAG_TEXT = (f"{TAG_SIGNATURE}\n# This file is a cache directory tag created by robust-irl "
             "(rirl).\n# For information about cache directory tags, see:\n"
             "#\thttps://bford.info/cachedir/\n")
KEY = re.compile(r"[0-9a-f]{64}")  # every pattern is matched whole (fullmatch), ASCII only
WRITING = re.compile(r"\.(?P<key>[0-9a-f]{12})\.(?P<host>[^./]+)\.(?P<pid>\d+)\.\w+", re.ASCII)
REMOVING = re.compile(r"\.removed-[0-9a-f]{12,64}\.(?P<host>[^./]+)\.(?P<pid>\d+)", re.ASCII)
ASIDE = re.compile(r"\.(?:damaged|old)-[0-9a-f]{12}\.\w+", re.ASCII)


def canonical_json(obj: Any) -> str:
    return json.dumps(obj, sort_keys=True, separators=(",", ":"), ensure_ascii=True, default=str)


def stage_key(stage: str, version: str | int, config: Any, seed: int | None,
              inputs: list[str]) -> str:
    """The cache key (hex SHA-256) of one stage run."""
    parts = {"stage": stage, "version": str(version), "config": config, "seed": seed,
             "inputs": list(inputs)}
    return hashlib.sha256(canonical_json(parts).encode()).hexdigest()


def default_root() -> Path:
    env = os.environ.get(ENV_VAR)
    return Path(env) if env else Path.cwd() / ".rirl-cache"


def _versions() -> dict[str, str]:
    out = {}
    for name in PACKAGES:
        try:
            out[name] = importlib_metadata.version(name)
        except importlib_metadata.PackageNotFoundError:
            pass
    return out


def _git_commit() -> str | None:
    try:
        here = Path(__file__).resolve().parent
        res = subprocess.run(["git", "-C", str(here), "rev-parse", "HEAD"], capture_output=True,
                             text=True, timeout=5)
        return res.stdout.strip() or None if res.returncode == 0 else None
    except (OSError, subprocess.SubprocessError):
        return None


_HOST = (os.uname().nodename if hasattr(os, "uname") else "host").replace(".", "-") or "host"


def _remove_dead_temporaries(stage_dir: Path, key: str) -> None:
    """Remove temporaries of ``key`` left by processes of this host that no longer run (a killed
    stage). Never read either way (they are not at an entry's place); this only frees the disk."""
    for d in stage_dir.glob(f".{key[:12]}.{_HOST}.*"):
        parts = d.name.split(".")
        try:
            pid = int(parts[3])
        except (IndexError, ValueError):
            continue
        if pid == os.getpid() or _alive(pid):
            continue
        shutil.rmtree(d, ignore_errors=True)


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except OSError:
        return True  # exists, not ours
    return True


def _mode(path: Path) -> int | None:
    """``path``'s own mode (a symlink's, not its target's); None when it does not exist."""
    try:
        return os.lstat(path).st_mode
    except OSError:
        return None


def real_dir(path: Path) -> bool:
    """A directory, and not a symlink to one."""
    mode = _mode(path)
    return mode is not None and stat.S_ISDIR(mode)


def real_file(path: Path) -> bool:
    """A regular file, and not a symlink to one."""
    mode = _mode(path)
    return mode is not None and stat.S_ISREG(mode)


def in_stage(path: Path) -> str:
    """What ``path`` (a child of a stage folder) is: ``"entry"``, ``"temporary"`` (the
    cache's, see the module docstring), ``"link"`` (a symlink, never followed) or
    ``"foreign"`` (not the cache's)."""
    if os.path.islink(path):
        return "link"
    if not real_dir(path):
        return "foreign"
    if KEY.fullmatch(path.name):
        return "entry" if real_file(path / MANIFEST) else "foreign"
    if any(p.fullmatch(path.name) for p in (WRITING, REMOVING, ASIDE)):
        return "temporary"
    return "foreign"


def in_root(path: Path) -> str:
    """What ``path`` (a child of a cache root) is: ``"tag"``, ``"stage"``, ``"examples"``,
    ``"link"`` or ``"foreign"``."""
    if os.path.islink(path):
        return "link"
    if path.name == TAG and real_file(path):
        return "tag"
    if path.name in STAGES and real_dir(path):
        return "stage"
    if path.name == EXAMPLES_DIR and real_dir(path):
        return "examples"
    return "foreign"


def _example_file(path: Path) -> bool:
    """A simulated example log, or the temporary it is written to (``logs.simulate``)."""
    return real_file(path) and path.name.endswith((".mcap", ".part"))


def first_foreign(root: Path) -> Path | None:
    """The first path under ``root`` that is not of the cache's layout (None: ``root`` holds
    nothing else, so it can be taken for a cache made before roots were tagged)."""
    for child in sorted(root.iterdir()):
        kind = in_root(child)
        if kind in ("link", "foreign"):
            return child
        inside = sorted(child.iterdir()) if kind in ("stage", "examples") else []
        for p in inside:
            ours = in_stage(p) in ("entry", "temporary") if kind == "stage" else _example_file(p)
            if not ours:
                return p
    return None


def tagged(root: Path) -> bool:
    """Whether ``root`` carries a cache directory tag (a regular file that starts with the
    spec's signature)."""
    if not real_file(root / TAG):
        return False
    try:
        fd = os.open(root / TAG, os.O_RDONLY | getattr(os, "O_NOFOLLOW", 0))
    except OSError:
        return False
    with os.fdopen(fd, "rb") as fh:
        return fh.read(len(TAG_SIGNATURE)) == TAG_SIGNATURE.encode()


def write_tag(root: Path) -> None:
    """Tag ``root`` as a cache (never over a file or symlink that is there)."""
    flags = os.O_WRONLY | os.O_CREAT | os.O_EXCL | getattr(os, "O_NOFOLLOW", 0)
    try:
        fd = os.open(root / TAG, flags, 0o666)
    except FileExistsError:
        return
    with os.fdopen(fd, "w") as fh:
        fh.write(_TAG_TEXT)


def umask() -> int:
    """The process's umask (read from /proc where it can be, without changing it)."""
    try:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith("Umask:"):
                return int(line.split()[1], 8)
    except (OSError, ValueError, IndexError):
        pass
    mask = os.umask(0o022)  # elsewhere: read it by setting it, then put it back
    os.umask(mask)
    return mask


def publish_modes(path: str | Path) -> None:
    """Give a finished output the modes of a normally created one: ``0666 & ~umask`` for a
    file, ``0777 & ~umask`` for a directory and its subdirectories, the files in it too
    (``tempfile.mkdtemp`` and ``mkstemp`` make them 0700 and 0600)."""
    path = Path(path)
    mask = umask()
    if path.is_dir():
        for p in path.rglob("*"):
            os.chmod(p, (0o777 if p.is_dir() else 0o666) & ~mask)
        os.chmod(path, 0o777 & ~mask)
    else:
        os.chmod(path, 0o666 & ~mask)


def _now() -> str:
    """The time now, UTC, ISO 8601 to the second (``2026-01-31T12:00:00Z``)."""
    import datetime

    now = datetime.datetime.now(datetime.timezone.utc).replace(microsecond=0)
    return now.isoformat().replace("+00:00", "Z")


def _stderr_warning(message: str) -> None:
    print(f"rirl: warning: {message}", file=sys.stderr, flush=True)


class CacheEntry(NamedTuple):
    """An entry of the cache.

    Attributes:
        path: the entry's directory (its files and ``manifest.json``).
        hit: True when it was found in the cache, False when it was computed now.
    """

    path: Path
    hit: bool


class Cache:
    """A cache rooted at ``root`` (see the module docstring)."""

    def __init__(self, root: str | Path | None = None, warn: Callable[[str], None] | None = None):
        self.root = Path(root) if root is not None else default_root()
        self.warn = warn or _stderr_warning

    @classmethod
    def of_entry(cls, entry: str | Path, warn: Callable[[str], None] | None = None
                 ) -> tuple[Cache, dict]:
        """The cache an entry directory lives in, and the entry's manifest. Raises
        ``UserError`` when ``entry`` is not a cache entry (no manifest, or one that names
        another stage or key than the entry's place)."""
        entry = Path(entry)
        try:
            manifest = json.loads((entry / MANIFEST).read_text())
        except (OSError, ValueError):
            raise UserError(f"{entry}: not a cache entry (no readable {MANIFEST})") from None
        if (manifest.get("stage"), manifest.get("key")) != (entry.parent.name, entry.name):
            raise UserError(f"{entry}: not in a cache (its manifest names "
                            f"{manifest.get('stage')}/{manifest.get('key')})")
        return cls(entry.parent.parent, warn), manifest

    def ensure_root(self) -> None:
        """Create the root if missing, with its cache directory tag. An existing root without
        one is tagged only when it holds nothing but the cache's layout (an older release's
        cache); otherwise it stays untagged, and ``rirl cache clear`` refuses it."""
        if tagged(self.root):
            return
        try:
            self.root.mkdir(parents=True)
        except FileExistsError:
            if not self.root.is_dir():
                return  # not a folder: writing the entry fails with the OS's error
            if first_foreign(self.root) is not None:
                return
        write_tag(self.root)

    def entry_dir(self, stage: str, key: str) -> Path:
        return self.root / stage / key

    def lookup(self, stage: str, key: str) -> Path | None:
        """The entry's directory if it exists (has its manifest) and its files match their
        checksums; else None. A damaged entry is moved aside with a warning."""
        d = self.entry_dir(stage, key)
        if not (d / MANIFEST).is_file():
            return None
        bad = self.verify(d)
        if not bad:
            return d
        self._discard(d, bad)
        return None

    def manifest(self, path: str | Path) -> dict:
        return json.loads((Path(path) / MANIFEST).read_text())

    def verify(self, path: str | Path) -> list[str]:
        """Files of an entry whose SHA-256 differs from its manifest (empty: intact). A
        manifest that cannot be read or lists no checksums counts as damaged itself."""
        path = Path(path)
        try:
            files = self.manifest(path).get("files")
        except (OSError, ValueError, AttributeError):
            return [MANIFEST]
        if not isinstance(files, dict):
            return [MANIFEST]
        bad = []
        for name, digest in files.items():
            f = path / name
            try:
                ok = f.is_file() and sha256_file(f) == digest
            except OSError:
                ok = False
            if not ok:
                bad.append(name)
        return bad

    def _discard(self, d: Path, bad: list[str]) -> None:
        """Move a damaged entry out of the way (atomically), so that it is recomputed."""
        self.warn(f"cache entry {d} is damaged ({', '.join(bad)} edited, truncated or missing): "
                  "not trusted, recomputing it")
        try:
            trash = Path(tempfile.mkdtemp(prefix=f".damaged-{d.name[:12]}.", dir=d.parent))
            os.replace(d, trash / "entry")
        except OSError:
            return  # another process moved it first
        if not self.verify(trash / "entry"):
            # what was moved is intact: another process published a fresh entry in between
            try:
                os.rename(trash / "entry", d)
            except OSError:
                pass
        shutil.rmtree(trash, ignore_errors=True)

    def put(self, stage: str, key: str, build: Callable[[Path], None], *, version: str | int,
            config: Any, seed: int | None, inputs: list[str], force: bool = False) -> Path:
        """Compute an entry with ``build(tmpdir)`` (which writes the files) and publish it.

        Returns the entry's directory. With ``force`` an existing entry is replaced.
        """
        final = self.entry_dir(stage, key)
        self.ensure_root()
        final.parent.mkdir(parents=True, exist_ok=True)
        _remove_dead_temporaries(final.parent, key)
        tmp = Path(tempfile.mkdtemp(prefix=f".{key[:12]}.{_HOST}.{os.getpid()}.", dir=final.parent))
        try:
            build(tmp)
            files = {p.name: sha256_file(p) for p in sorted(tmp.iterdir()) if p.is_file()}
            manifest = {
                "stage": stage, "version": str(version), "key": key, "seed": seed,
                "config": config, "inputs": list(inputs), "files": files,
                "packages": _versions(), "git_commit": _git_commit(),
                "created": _now(),
            }
            (tmp / MANIFEST).write_text(json.dumps(manifest, indent=2, sort_keys=True) + "\n")
            publish_modes(tmp)
            if force and final.exists():
                trash = Path(tempfile.mkdtemp(prefix=f".old-{key[:12]}.", dir=final.parent))
                os.replace(final, trash / "entry")
                shutil.rmtree(trash, ignore_errors=True)
            elif final.exists() and not (final / MANIFEST).is_file():
                # a leftover without manifest: not an entry
                shutil.rmtree(final, ignore_errors=True)
            elif final.exists() and (bad := self.verify(final)):
                self._discard(final, bad)  # damaged since lookup: replace it
            try:
                os.rename(tmp, final)
            except OSError:
                if (final / MANIFEST).is_file():  # another process published it first
                    shutil.rmtree(tmp, ignore_errors=True)
                    return final
                raise
            return final
        except BaseException:
            shutil.rmtree(tmp, ignore_errors=True)
            raise

    def get_or_build(self, stage: str, key: str, build: Callable[[Path], None], *,
                     version: str, config: Any, seed: int | None, inputs: list[str],
                     force: bool = False) -> CacheEntry:
        """The entry ``key`` of ``stage``: looked up, or (missing, damaged or ``force``) built
        with ``build(tmpdir)`` and published. When another process publishes the same entry
        first, its copy is the one returned (they are the same computation)."""
        if not force and (found := self.lookup(stage, key)) is not None:
            return CacheEntry(found, True)
        path = self.put(stage, key, build, version=version, config=config, seed=seed,
                        inputs=inputs, force=force)
        return CacheEntry(path, False)

    def copy_out(self, path: str | Path, out: str | Path) -> Path:
        """Copy an entry's files (manifest included) into directory ``out``."""
        out = Path(out)
        out.mkdir(parents=True, exist_ok=True)
        for p in sorted(Path(path).iterdir()):
            if p.is_file():
                shutil.copyfile(p, out / p.name)
        return out
