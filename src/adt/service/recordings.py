"""The recordings the service holds, read-only, one folder per content:
``<folder>/<sha256>/<name>`` (a file, or a rosbag2 bag folder).

Bytes arrive in a temporary place (``<folder>/.incoming``), are hashed as they come, and are
moved into place only when whole and matching the sha256 the sender announced; a cut upload,
a lie or a full disk leaves nothing behind but a temporary file, which :meth:`cleanup`
removes at the next start. A file's sha256 is its bytes'; a bag's is ``adt ingest``'s (over
its ``metadata.yaml`` and split files, :func:`~adt.pipeline.mcap.rosbag2.bag_sha256`), so
the same drive has the same id however it arrived. A bag is sent as a tar of its folder.
"""

from __future__ import annotations

import hashlib
import os
import re
import shutil
import stat
import tarfile
import tempfile
from pathlib import Path, PurePosixPath

from adt.atomic import fsync_folder
from adt.errors import ConfigError, IntegrityError
from adt.pipeline import BAG_METADATA, bag_sha256, bag_split_files, file_sha256, is_rosbag2
from adt.service.records import RECORDING_NAME_PATTERN, RecordingKind

#: Most members of a bag's tar (its metadata.yaml and split files).
MAX_BAG_MEMBERS = 10_001
_NAME = re.compile(RECORDING_NAME_PATTERN)


def check_name(name: str) -> str:
    """A recording's name as kept: a plain base name (no folder, no leading dot)."""
    if _NAME.fullmatch(name) is None:
        raise ConfigError(f"recording name {name!r}: use 1-200 of A-Z a-z 0-9 . _ - "
                          "(no folder), starting with a letter or digit")
    return name


def recording_id(sha256: str) -> str:
    """The id of the recording with this sha256."""
    return f"rec-{sha256[:16]}"


def _read_only(path: Path) -> None:
    """Files 0444 and folders 0555 below and at ``path``."""
    if path.is_dir():
        for sub in sorted(path.rglob("*"), reverse=True):
            sub.chmod(0o555 if sub.is_dir() else 0o444)
        path.chmod(0o555)
    else:
        path.chmod(0o444)


class PendingRecording:
    """An upload being received: chunks to a temporary file, hashed as they come; it is a
    recording only after :meth:`commit` (:meth:`abort` drops it)."""

    def __init__(self, store: RecordingStore, name: str, kind: RecordingKind, sha256: str,
                 max_bytes: int) -> None:
        self.store, self.name, self.kind, self.sha256 = store, name, kind, sha256
        self.max_bytes = max_bytes
        self.size = 0
        store.incoming.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix="upload-", dir=store.incoming)
        self.tmp = Path(tmp)
        self._handle = os.fdopen(fd, "wb")
        self._hash = hashlib.sha256()

    def write(self, chunk: bytes) -> None:
        """Append ``chunk``; past ``max_bytes`` a ConfigError (the upload is too large)."""
        self.size += len(chunk)
        if self.size > self.max_bytes:
            raise ConfigError(f"a recording may have at most {self.max_bytes} bytes")
        self._handle.write(chunk)
        if self.kind == "file":
            self._hash.update(chunk)

    def commit(self) -> tuple[Path, int]:
        """Check the sha256 and move the recording into place: (where it is kept, its size
        [bytes]). An IntegrityError when the bytes are not what was announced (nothing kept);
        a bag whose tar is not a bag folder is a ConfigError."""
        try:
            self._handle.flush()
            os.fsync(self._handle.fileno())
            self._handle.close()
            if self.kind == "file":
                got = self._hash.hexdigest()
                if got != self.sha256:
                    raise IntegrityError(f"{self.name}: the bytes received hash to {got}, not "
                                         f"the announced {self.sha256} (nothing kept)")
                return self.store.place(self.tmp, self.name, self.sha256), self.size
            folder = self.tmp.with_name(self.tmp.name + ".bag")
            try:
                _untar_bag(self.tmp, folder / self.name)
                got, size = bag_sha256(folder / self.name)
                if got != self.sha256:
                    raise IntegrityError(f"{self.name}: the bag received hashes to {got}, not "
                                         f"the announced {self.sha256} (nothing kept)")
                return self.store.place(folder / self.name, self.name, self.sha256), size
            finally:
                shutil.rmtree(folder, ignore_errors=True)
        finally:
            self.abort()

    def abort(self) -> None:
        """Drop what was received."""
        if not self._handle.closed:
            self._handle.close()
        self.tmp.unlink(missing_ok=True)


def _untar_bag(tar_path: Path, dest: Path) -> None:
    """Unpack a bag's tar into ``dest``: regular files only, each inside the folder, at most
    :data:`MAX_BAG_MEMBERS`; then check it is a bag whose split files are all there."""
    dest.mkdir(parents=True)
    try:
        with tarfile.open(tar_path, mode="r:") as tar:
            for k, member in enumerate(tar):
                if k >= MAX_BAG_MEMBERS:
                    raise ConfigError(f"a bag may have at most {MAX_BAG_MEMBERS} files")
                rel = PurePosixPath(member.name)
                if (not member.isfile() or rel.is_absolute() or ".." in rel.parts
                        or not rel.parts):
                    raise ConfigError(f"bag member {member.name!r}: only regular files inside "
                                      "the bag folder")
                target = dest.joinpath(*rel.parts)
                target.parent.mkdir(parents=True, exist_ok=True)
                src = tar.extractfile(member)
                if src is None:
                    raise ConfigError(f"bag member {member.name!r} cannot be read")
                with src, open(target, "xb") as out:
                    shutil.copyfileobj(src, out, 1 << 20)
    except (tarfile.TarError, EOFError) as exc:
        raise ConfigError(f"the bag upload is not a whole tar of its folder ({exc})") from None
    except FileExistsError as exc:
        raise ConfigError(f"bag member {exc.filename!r} is given twice") from None
    if not is_rosbag2(dest):
        raise ConfigError(f"the bag upload has no {BAG_METADATA}")
    bag_split_files(dest)  # every split file it lists is there (an InputFileError if not)


class RecordingStore:
    """Recordings under ``folder``, read-only once kept."""

    def __init__(self, folder: Path) -> None:
        self.folder = folder
        self.incoming = folder / ".incoming"

    def begin(self, name: str, kind: RecordingKind, sha256: str,
              max_bytes: int) -> PendingRecording:
        """A receiver for one upload (``kind`` ``rosbag2``: a tar of the bag folder)."""
        if re.fullmatch(r"[0-9a-f]{64}", sha256) is None:
            raise ConfigError("a recording's sha256 is 64 lower-case hex digits")
        return PendingRecording(self, check_name(name), kind, sha256, max_bytes)

    def place(self, src: Path, name: str, sha256: str) -> Path:
        """Move ``src`` (a file or folder beside the store) to ``<sha256>/<name>``, read-only;
        where the content is held already, the held copy (``src`` is dropped)."""
        home = self.folder / sha256
        target = home / name
        if home.is_dir() and any(home.iterdir()):
            held = next(home.iterdir())
            if src.is_dir():
                shutil.rmtree(src)
            else:
                src.unlink(missing_ok=True)
            return held
        home.mkdir(parents=True, exist_ok=True)
        _read_only(src)
        os.replace(src, target)
        fsync_folder(home, strict=True)
        return target

    def adopt(self, path: Path) -> tuple[Path, str, int, RecordingKind]:
        """Copy a dropped file or bag folder into the store (the original is left as it
        is): (where it is kept, its sha256, size [bytes], kind)."""
        name = check_name(path.name)
        kind: RecordingKind = "rosbag2" if is_rosbag2(path) else "file"
        self.incoming.mkdir(parents=True, exist_ok=True)
        tmp = Path(tempfile.mkdtemp(prefix="drop-", dir=self.incoming))
        try:
            copy = tmp / name
            if kind == "rosbag2":
                copy.mkdir()
                for f in [path / BAG_METADATA, *bag_split_files(path)]:
                    rel = f.relative_to(path)
                    (copy / rel).parent.mkdir(parents=True, exist_ok=True)
                    shutil.copyfile(f, copy / rel)
                sha256, size = bag_sha256(copy)
            else:
                shutil.copyfile(path, copy)
                sha256, size = file_sha256(copy), copy.stat().st_size
            return self.place(copy, name, sha256), sha256, size, kind
        finally:
            shutil.rmtree(tmp, ignore_errors=True)

    def cleanup(self, keep: set[str]) -> list[Path]:
        """Remove what a stopped service left: temporary uploads and copies, and kept
        content that no recording row names (a crash between the two); the paths removed."""
        removed: list[Path] = []
        if self.incoming.is_dir():
            for p in self.incoming.iterdir():
                _remove(p)
                removed.append(p)
        if self.folder.is_dir():
            for home in self.folder.iterdir():
                if home.name.startswith(".") or not home.is_dir():
                    continue
                if not any(str(p) in keep for p in home.iterdir()):
                    _remove(home)
                    removed.append(home)
        return removed


def _remove(path: Path) -> None:
    """Delete a file or a read-only folder tree."""
    if path.is_dir() and not path.is_symlink():
        for sub in [path, *path.rglob("*")]:
            if sub.is_dir():
                sub.chmod(stat.S_IRWXU)
        shutil.rmtree(path)
    else:
        path.unlink(missing_ok=True)
