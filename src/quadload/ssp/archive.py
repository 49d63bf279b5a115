"""Safe extraction of SSP archives (``.ssp``) and of the FMUs inside them.

Both are zip files written by other tools, so every entry is checked before
anything is written:

* the file is a zip and its central directory is readable (not corrupt);
* no entry names an absolute path, a drive, a ``..`` component or uses a
  backslash (zip-slip); no entry is a symlink, device or fifo (the zip's
  Unix mode bits) and none is encrypted;
* no two entries collide once their names are normalised (``a/./b`` and
  ``a/b``, case, Unicode NFC, a file that is also a directory);
* the archive has at most ``MAX_ENTRIES`` entries, its unpacked size is at
  most ``MAX_UNPACKED_BYTES`` and no entry larger than ``RATIO_MIN_BYTES``
  expands more than ``MAX_COMPRESSION_RATIO`` times (a zip bomb); sizes are
  counted again while writing, so a lying header does not help;
* the required member (``SystemStructure.ssd`` or ``modelDescription.xml``)
  is at the top level.

``extracted(ssp)`` unpacks into a private temporary directory (mode 0700)
that is removed when the ``with`` block ends, however it ends.
"""
from __future__ import annotations

import contextlib
import os
import posixpath
import shutil
import stat
import tempfile
import unicodedata
import zipfile
import zlib
from pathlib import Path
from typing import Dict, Iterator, List, Optional, Union

from ..errors import SSPError

PathLike = Union[str, os.PathLike]

#: Cap on the total unpacked size of one archive (bytes).
MAX_UNPACKED_BYTES = 512 * 1024 * 1024
#: Cap on the number of entries of one archive.
MAX_ENTRIES = 10_000
#: An entry expanding more than this many times is refused as a zip bomb ...
MAX_COMPRESSION_RATIO = 200
#: ... when it unpacks to more than this many bytes (small files may be very compressible).
RATIO_MIN_BYTES = 1024 * 1024

SSD_NAME = "SystemStructure.ssd"
MODEL_DESCRIPTION = "modelDescription.xml"

_CHUNK = 1 << 16


def _mib(n: int) -> str:
    return f"{n / (1024 * 1024):.0f} MB"


def _normalised_key(name: str) -> str:
    """The key two entry names collide under: ``a/./b`` ~ ``a/b``, case-
    and Unicode-normalisation-insensitive (as on macOS/Windows file systems)."""
    path = posixpath.normpath(name.rstrip("/"))
    return unicodedata.normalize("NFC", path).casefold()


def _entry_kind(info: zipfile.ZipInfo) -> str:
    """``"dir"``, ``"file"`` or the name of a forbidden special file type."""
    mode = info.external_attr >> 16
    if info.create_system == 3 and stat.S_IFMT(mode):   # Unix mode bits present
        if stat.S_ISLNK(mode):
            return "symlink"
        if stat.S_ISDIR(mode):
            return "dir"
        if not stat.S_ISREG(mode):
            return "special file"
    if info.is_dir():
        return "dir"
    return "file"


def _check_name(name: str, where: str) -> List[str]:
    """The path components of entry ``name``; SSPError when it is unsafe."""
    if not name or "\x00" in name:
        raise SSPError("entry with an empty or NUL-containing name", where)
    if "\\" in name:
        raise SSPError(f"entry {name!r}: backslash in name (ambiguous path separator); refused", where)
    if name.startswith("/") or (len(name) > 1 and name[1] == ":"):
        raise SSPError(f"entry {name!r}: absolute path; refused (zip-slip)", where)
    parts = [p for p in name.rstrip("/").split("/") if p not in ("", ".")]
    if ".." in parts:
        raise SSPError(f"entry {name!r}: '..' in path; refused (zip-slip)", where)
    if not parts:
        raise SSPError(f"entry {name!r}: names no file", where)
    return parts


def check_zip(zf: zipfile.ZipFile, where: str, required: Optional[str] = None,
              max_bytes: int = MAX_UNPACKED_BYTES) -> List[zipfile.ZipInfo]:
    """Validate every entry of ``zf`` (see the module docstring) and return
    the entries in archive order. ``where`` names the archive in errors."""
    infos = zf.infolist()
    if len(infos) > MAX_ENTRIES:
        raise SSPError(f"{len(infos)} entries, more than the cap of {MAX_ENTRIES}; refused", where)
    canon: Dict[str, str] = {}         # normalised key -> canonical name ("a/b")
    names: Dict[str, str] = {}         # normalised key -> the entry's name, for messages
    kinds: Dict[str, str] = {}         # normalised key -> "file" | "dir"
    implicit = set()                   # directories known only as parents so far
    total = 0
    for info in infos:
        name = info.filename
        parts = _check_name(name, where)
        kind = _entry_kind(info)
        if kind not in ("file", "dir"):
            raise SSPError(f"entry {name!r} is a {kind}; refused", where)
        if info.flag_bits & 0x1:
            raise SSPError(f"entry {name!r} is encrypted; not supported", where)
        path = "/".join(parts)
        key = _normalised_key(path)
        if key in implicit and canon[key] == path:
            if kind == "file":
                raise SSPError(f"entry {name!r} is a file but other entries lie below it; "
                               f"refused", where)
            implicit.discard(key)      # the explicit entry of a directory seen as a parent
        elif key in kinds:
            other = names[key]
            if other == name:
                raise SSPError(f"entry {name!r} appears twice; refused", where)
            raise SSPError(f"entries {other!r} and {name!r} collide after normalisation "
                           f"(case, Unicode, './'); refused", where)
        canon[key], names[key], kinds[key] = path, name, kind
        # every parent must be (or become) a directory, never a file
        for i in range(1, len(parts)):
            prefix = "/".join(parts[:i])
            parent = _normalised_key(prefix)
            if parent not in kinds:
                canon[parent], names[parent], kinds[parent] = prefix, prefix + "/", "dir"
                implicit.add(parent)
            elif kinds[parent] == "file":
                raise SSPError(f"entry {name!r} lies below {names[parent]!r}, which is a file; "
                               f"refused", where)
            elif canon[parent] != prefix:
                raise SSPError(f"entries below {names[parent]!r} and {prefix + '/'!r} collide "
                               f"after normalisation (case, Unicode, './'); refused", where)
        if kind == "file":
            size = info.file_size
            total += size
            if total > max_bytes:
                raise SSPError(f"unpacks to more than {_mib(max_bytes)} (the cap on archive "
                               f"size); refused", where)
            if size > RATIO_MIN_BYTES and size > MAX_COMPRESSION_RATIO * max(info.compress_size, 1):
                raise SSPError(f"entry {name!r} expands {size // max(info.compress_size, 1)}-fold "
                               f"(cap {MAX_COMPRESSION_RATIO}), a zip bomb; refused", where)
    if required is not None:
        key = _normalised_key(required)
        if canon.get(key) != required or kinds[key] != "file":
            raise SSPError(f"no {required} at the top level of the archive", where)
    return infos


def _extract_into(zf: zipfile.ZipFile, infos: List[zipfile.ZipInfo], dest: Path, where: str,
                  max_bytes: int) -> None:
    root = dest.resolve()
    written = 0
    for info in infos:
        parts = [p for p in info.filename.rstrip("/").split("/") if p not in ("", ".")]
        target = root.joinpath(*parts)
        # defence in depth: the target must stay inside dest, even through
        # symlinks that might already exist there
        parent = target.parent.resolve() if target.parent.exists() else target.parent
        if not (str(parent) + os.sep).startswith(str(root) + os.sep):
            raise SSPError(f"entry {info.filename!r} would be written outside the "
                           f"destination; refused", where)
        if _entry_kind(info) == "dir":
            target.mkdir(parents=True, exist_ok=True)
            continue
        target.parent.mkdir(parents=True, exist_ok=True)
        if target.is_symlink():
            raise SSPError(f"entry {info.filename!r}: destination is a symlink; refused", where)
        limit = info.file_size
        try:
            with zf.open(info) as src, open(target, "xb") as out:
                got = 0
                while True:
                    chunk = src.read(_CHUNK)
                    if not chunk:
                        break
                    got += len(chunk)
                    written += len(chunk)
                    if got > limit:
                        raise SSPError(f"entry {info.filename!r} is larger than its header "
                                       f"says; refused", where)
                    if written > max_bytes:
                        raise SSPError(f"unpacks to more than {_mib(max_bytes)} (the cap on "
                                       f"archive size); refused", where)
                    out.write(chunk)
        except FileExistsError:
            raise SSPError(f"entry {info.filename!r} exists already in the destination", where) \
                from None
        except (zipfile.BadZipFile, zlib.error, EOFError, NotImplementedError) as exc:
            raise SSPError(f"corrupt zip: entry {info.filename!r}: {exc}", where) from None


def _open_zip(path: Path, where: str) -> zipfile.ZipFile:
    if not path.exists():
        raise SSPError("no such file", where)
    if path.is_dir():
        raise SSPError("is a directory, not a zip archive", where)
    try:
        return zipfile.ZipFile(path)
    except zipfile.BadZipFile as exc:
        with open(path, "rb") as f:
            head = f.read(4)
        if head[:2] != b"PK":
            raise SSPError("not a zip archive", where) from None
        raise SSPError(f"corrupt zip: {exc}", where) from None
    except (OSError, ValueError, EOFError) as exc:
        raise SSPError(f"corrupt zip: {exc}", where) from None


def safe_extract(archive: PathLike, dest: PathLike, required: Optional[str] = None,
                 max_bytes: int = MAX_UNPACKED_BYTES) -> Path:
    """Check ``archive`` (see the module docstring) and unpack it into
    ``dest`` (created if missing; existing files are never overwritten).
    Returns ``dest``. Raises ``SSPError`` naming the archive."""
    path = Path(archive)
    where = str(archive)
    dest = Path(dest)
    with _open_zip(path, where) as zf:
        try:
            infos = check_zip(zf, where, required, max_bytes)
        except (zipfile.BadZipFile, ValueError) as exc:
            raise SSPError(f"corrupt zip: {exc}", where) from None
        dest.mkdir(parents=True, exist_ok=True)
        _extract_into(zf, infos, dest, where, max_bytes)
    return dest


def safe_extract_fmu(fmu_path: PathLike, dest: PathLike) -> Path:
    """Unpack an FMU (a zip with ``modelDescription.xml``) into ``dest`` with
    the same checks as an SSP archive; use instead of ``fmpy.extract``."""
    return safe_extract(fmu_path, dest, required=MODEL_DESCRIPTION)


@contextlib.contextmanager
def extracted(ssp: PathLike, required: Optional[str] = SSD_NAME) -> Iterator[Path]:
    """``with extracted("x.ssp") as root:`` -- the checked archive unpacked into
    a private temporary directory, removed when the block ends."""
    tmp = Path(tempfile.mkdtemp(prefix="quadload-ssp-"))
    try:
        safe_extract(ssp, tmp, required=required)
        yield tmp
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def make_private_copy(ssp: PathLike, required: Optional[str] = SSD_NAME) -> Path:
    """Unpack ``ssp`` into a new private temporary directory and return it;
    the caller removes it (``shutil.rmtree``). On error nothing is left."""
    tmp = Path(tempfile.mkdtemp(prefix="quadload-ssp-"))
    try:
        safe_extract(ssp, tmp, required=required)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return tmp
