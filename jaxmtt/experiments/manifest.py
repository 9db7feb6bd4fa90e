"""The manifest of a results directory: what every trial file must contain, byte for byte.

``OUT/manifest.jsonl`` holds one standard-JSON object per line, one per trial file written::

    {"config_hash": "<64 hex>", "file": "trials/base/00001.npz", "sha256": "<64 hex>",
     "size": 61234}

(on one line).

* ``file`` is the path relative to ``OUT`` (``/``-separated), ``sha256`` the SHA-256 hex digest of
  the file's bytes, ``size`` its length in bytes, ``config_hash`` the configuration the trial was
  computed for (``OUT/config.json``). For a file recorded more than once (a trial recomputed),
  the last line wins; lines of another configuration hash are ignored.
* ``jaxmtt run`` appends (and flushes to disk) a trial's line *before* renaming the trial file
  into place, so a file under its final name always has its line; a kill between the two leaves a
  line without a file, which is harmless (the trial is simply not done). A killed run may leave an
  unterminated last line: it is ignored, as is any line that is not a JSON object of this form.
* At the end of ``jaxmtt run`` and ``jaxmtt merge`` the log is rewritten (atomically) with one line
  per existing trial file, sorted by path, so the same results give the same manifest bytes.

``jaxmtt report``, ``plot``, ``merge`` and ``verify`` check every trial file against it and name
every file that differs; ``jaxmtt run`` recomputes such a file (see :mod:`jaxmtt.experiments.run`).
The format is plain enough to check by hand: ``sha256sum trials/base/00001.npz``.
"""

from __future__ import annotations

import hashlib
import json
import os
import re
import stat
from dataclasses import dataclass
from pathlib import Path

from jaxmtt.experiments.storage import dumps_json, fsync_dir, write_bytes

#: File name of the manifest inside a results directory.
MANIFEST_NAME = "manifest.jsonl"

#: Folder (inside a results directory) where ``jaxmtt run`` moves what it cannot trust.
DAMAGED_DIR = "damaged"

#: Name of a trial file: ``<index>.npz`` (five digits or more).
TRIAL_FILE_RE = re.compile(r"[0-9]+\.npz\Z")

_HEX64 = re.compile(r"[0-9a-f]{64}\Z")


@dataclass(frozen=True)
class ManifestEntry:
    """What one trial file must be.

    Attributes:
        file: Path relative to the results directory, ``/``-separated.
        sha256: SHA-256 hex digest of its bytes.
        size: Its length in bytes.
    """

    file: str
    sha256: str
    size: int


def sha256_bytes(data: bytes) -> str:
    """SHA-256 hex digest of ``data``."""
    return hashlib.sha256(data).hexdigest()


def rel_name(root: Path, path: Path) -> str:
    """``path`` relative to ``root``, ``/``-separated (the manifest's ``file``)."""
    return path.relative_to(root).as_posix()


class Manifest:
    """The manifest of one results directory, for one configuration hash.

    Args:
        root: The results directory.
        config_hash: The directory's configuration hash (lines of another hash are ignored).
    """

    def __init__(self, root: Path, config_hash: str):
        self.root = Path(root)
        self.config_hash = config_hash
        self.entries: dict[str, ManifestEntry] = {}
        self.exists = False
        self.ignored_lines = 0
        self._load()

    @property
    def path(self) -> Path:
        """``root/manifest.jsonl``."""
        return self.root / MANIFEST_NAME

    def _load(self) -> None:
        path = self.path
        if not os.path.lexists(path):
            return
        if not path.is_file():
            raise ValueError(
                f"{path}: is not a file (a results directory's manifest must be a regular file); "
                "move it away"
            )
        self.exists = True
        try:
            text = path.read_bytes().decode("utf-8", errors="replace")
        except OSError as exc:
            raise ValueError(f"{path}: cannot read the manifest ({exc.strerror or exc})") from None
        for line in text.splitlines():
            entry = _parse_line(line, self.config_hash)
            if entry is None:
                self.ignored_lines += bool(line.strip())
                continue
            self.entries[entry.file] = entry

    def get(self, rel: str) -> ManifestEntry | None:
        """The entry of ``rel`` (a path relative to the root), or None."""
        return self.entries.get(rel)

    def check(self, rel: str, data: bytes) -> str | None:
        """Why ``data`` (the bytes of ``rel``) is not what the manifest records; None if it is.

        Returns:
            ``None`` when the file is recorded with this size and SHA-256; otherwise a reason,
            starting with ``"not recorded"`` for a file without an entry.
        """
        entry = self.entries.get(rel)
        if entry is None:
            if self.exists:
                return f"not recorded in {MANIFEST_NAME}"
            return f"not recorded (the directory has no {MANIFEST_NAME})"
        if len(data) != entry.size:
            return (
                f"{len(data)} bytes where {MANIFEST_NAME} records {entry.size} (truncated or "
                "overwritten)"
            )
        digest = sha256_bytes(data)
        if digest != entry.sha256:
            return (
                f"SHA-256 {digest[:12]}... differs from {MANIFEST_NAME} ({entry.sha256[:12]}...): "
                "the file is damaged"
            )
        return None

    def record(self, rel: str, data: bytes) -> ManifestEntry:
        """Append the entry of ``rel`` holding ``data`` and flush it to disk."""
        entry = ManifestEntry(rel, sha256_bytes(data), len(data))
        line = self._line(entry)
        self.root.mkdir(parents=True, exist_ok=True)
        with open(self.path, "a+b") as f:
            f.seek(0, os.SEEK_END)
            if f.tell():  # a killed run may have left the last line unterminated
                f.seek(-1, os.SEEK_END)
                if f.read(1) != b"\n":
                    f.write(b"\n")
            f.write(line.encode() + b"\n")
            f.flush()
            os.fsync(f.fileno())
        if not self.exists:
            fsync_dir(self.root)
        self.exists = True
        self.entries[rel] = entry
        return entry

    def _line(self, entry: ManifestEntry) -> str:
        return dumps_json(
            {
                "config_hash": self.config_hash,
                "file": entry.file,
                "sha256": entry.sha256,
                "size": entry.size,
            },
            sort_keys=True,
        )

    def compact(self) -> None:
        """Rewrite the manifest atomically: one line per existing trial file, sorted by path."""
        keep = {rel: e for rel, e in self.entries.items() if os.path.isfile(self.root / rel)}
        self.entries = dict(sorted(keep.items()))
        text = "".join(self._line(e) + "\n" for e in self.entries.values())
        write_bytes(self.path, text.encode())
        self.exists = True


def _parse_line(line: str, config_hash: str) -> ManifestEntry | None:
    try:
        doc = json.loads(line)
    except ValueError:
        return None
    if not isinstance(doc, dict) or doc.get("config_hash") != config_hash:
        return None
    file, digest, size = doc.get("file"), doc.get("sha256"), doc.get("size")
    if not isinstance(file, str) or not file or file.startswith("/") or ".." in file.split("/"):
        return None
    if not isinstance(digest, str) or not _HEX64.match(digest):
        return None
    if not isinstance(size, int) or isinstance(size, bool) or size < 0:
        return None
    return ManifestEntry(file, digest, size)


def is_regular_file(path: Path) -> bool:
    """Whether ``path`` is a regular file itself (not a folder, a link or anything else)."""
    try:
        return stat.S_ISREG(os.lstat(path).st_mode)
    except OSError:
        return False


def move_aside(root: Path, path: Path) -> Path:
    """Move ``path`` (anything: a file, a folder, a link) to ``root/damaged/<its relative path>``.

    A numbered suffix (``.1``, ``.2``, ...) keeps earlier moves. Returns the new path.
    """
    dest = root / DAMAGED_DIR / path.relative_to(root)
    dest.parent.mkdir(parents=True, exist_ok=True)
    target, n = dest, 0
    while os.path.lexists(target):
        n += 1
        target = dest.with_name(f"{dest.name}.{n}")
    os.replace(path, target)
    return target
