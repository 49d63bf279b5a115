"""Build the component FMUs (``fmus/``) from ``quadload.components``.

Each FMU is a pythonfmu FMU whose resources hold its entry script (a module
of ``quadload.components`` with a unique name) and the pure-Python part of
quadload it needs (``physics``, ``control``, ``components/slave.py``): the FMU
needs a Python of the same minor version and nothing else installed.

Fixes over a plain ``pythonfmu build`` (Linux):

* the FMU's binary ``binaries/linux64/<model>.so`` is ``fmi2_guard``
  (``components/fmi2_guard.c``, compiled here with gcc against FMPy's FMI 2
  headers), which forwards to pythonfmu's library shipped next to it as
  ``pythonfmu-export.so``: it turns pythonfmu's fmi2Fatal for a Python
  exception into fmi2Error, never calls an instance again after it raised
  (pythonfmu would release its Python objects twice and crash the host),
  logs the exception as one line, and loads libpython with RTLD_GLOBAL;
* both libraries name ``libpythonX.Y.so.1.0`` as a needed library (the
  guard by linking, pythonfmu's by ``patchelf --add-needed``), with the
  building interpreter's library directory as run path, so the FMU loads in
  hosts without Python in the process (the ``ecos`` command line, C++
  libcosim) and not only in Python hosts that already loaded libpython;
* the GUID derives from a digest of every input of the build, so a rebuild
  from unchanged sources is skipped (idempotent) and a changed source is
  detected as stale.

Every FMU is written to a temporary file and renamed into place.
"""
from __future__ import annotations

import hashlib
import os
import shutil
import subprocess
import sys
import sysconfig
import tempfile
import uuid
import zipfile
from pathlib import Path
from typing import Dict, Iterable, List, Optional

from . import __version__, paths
from .components import ENTRY_SCRIPTS

#: Sub-packages and modules of quadload embedded in every FMU.
EMBEDDED = ("__init__.py", "physics", "control", "components/__init__.py", "components/slave.py")

#: ZIP timestamp of every entry, for reproducible archives.
ZIP_DATE = (2020, 1, 1, 0, 0, 0)

GUARD_SOURCE = paths.PACKAGE_DIR / "components" / "fmi2_guard.c"
#: pythonfmu's export library inside the FMU, loaded by the guard
INNER_LIBRARY = "pythonfmu-export.so"


class BuildError(RuntimeError):
    """The FMUs cannot be built (missing tool, failing pythonfmu, …)."""


def _embedded_files() -> List[Path]:
    files: List[Path] = []
    for item in EMBEDDED:
        path = paths.PACKAGE_DIR / item
        if path.is_dir():
            files.extend(sorted(p for p in path.rglob("*.py") if "__pycache__" not in p.parts))
        else:
            files.append(path)
    return files


def _require_pythonfmu():
    try:
        import pythonfmu
        from pythonfmu.builder import FmuBuilder
    except ImportError as exc:  # pragma: no cover - exercised by hand
        raise BuildError("pythonfmu is not installed: pip install pythonfmu "
                         f"(needed to build the FMUs; {exc})") from None
    return pythonfmu, FmuBuilder


def entry_script(model_name: str, script: Optional[os.PathLike] = None) -> Path:
    """The pythonfmu entry script of ``model_name``: ``script`` if given (any
    slave script whose module name is unique in the process, e.g. a test
    fixture), else the module of ``quadload.components`` for that model."""
    if script is not None:
        return Path(script).resolve()
    return paths.PACKAGE_DIR / "components" / f"{ENTRY_SCRIPTS[model_name]}.py"


def source_digest(model_name: str, script: Optional[os.PathLike] = None) -> str:
    """Digest of everything that goes into the FMU ``model_name``."""
    pythonfmu, _ = _require_pythonfmu()
    script = entry_script(model_name, script)
    h = hashlib.sha256()
    for part in (model_name, __version__, pythonfmu.__version__, sysconfig.get_python_version(),
                 sys.platform):
        h.update(part.encode() + b"\0")
    h.update(" ".join(_guard_command(Path("guard.so"))).encode() + b"\0")
    for path in [script, Path(__file__).resolve(), GUARD_SOURCE, *_embedded_files()]:
        label = path.relative_to(paths.PACKAGE_DIR) if path.is_relative_to(paths.PACKAGE_DIR) \
            else path.name
        h.update(str(label).encode() + b"\0")
        h.update(path.read_bytes() + b"\0")
    return h.hexdigest()


def expected_guid(model_name: str, script: Optional[os.PathLike] = None) -> str:
    from .components.slave import GUID_NAMESPACE
    return "{%s}" % uuid.uuid5(GUID_NAMESPACE, source_digest(model_name, script))


def fmu_guid(fmu: Path) -> Optional[str]:
    """GUID of a built FMU, or None if it is missing or unreadable."""
    from xml.etree.ElementTree import fromstring
    try:
        with zipfile.ZipFile(fmu) as zf:
            return fromstring(zf.read("modelDescription.xml")).get("guid")
    except (OSError, zipfile.BadZipFile, KeyError, SyntaxError):
        return None


def is_current(fmu: Path, model_name: str, script: Optional[os.PathLike] = None) -> bool:
    return fmu_guid(fmu) == expected_guid(model_name, script)


def python_soname() -> str:
    """Shared-library name of this interpreter's libpython (``libpython3.11.so.1.0``)."""
    name = sysconfig.get_config_var("INSTSONAME") or ""
    if not name.endswith(tuple(f".so{s}" for s in ("", ".1", ".1.0"))) or "python" not in name:
        raise BuildError(f"this Python ({sys.executable}) has no shared libpython "
                         f"(INSTSONAME = {name!r}); the FMUs need one to load in a C++ host")
    return name


def _patchelf() -> str:
    exe = shutil.which("patchelf") or str(Path(sys.executable).parent / "patchelf")
    if not Path(exe).exists():
        raise BuildError("patchelf is not installed: pip install patchelf")
    return exe


def link_libpython(binary: Path) -> None:
    """Record libpython as a needed library of ``binary`` (ELF, Linux)."""
    exe = _patchelf()
    soname = python_soname()
    needed = subprocess.run([exe, "--print-needed", str(binary)], capture_output=True,
                            text=True, check=True).stdout.split()
    if soname not in needed:
        subprocess.run([exe, "--add-needed", soname, str(binary)], check=True)
    libdir = sysconfig.get_config_var("LIBDIR")
    if libdir:
        subprocess.run([exe, "--set-rpath", libdir, str(binary)], check=True)


def _guard_command(output: Path) -> List[str]:
    import fmpy
    headers = Path(fmpy.__file__).parent / "c-code"
    libdir = sysconfig.get_config_var("LIBDIR") or ""
    soname = python_soname()
    return [os.environ.get("CC", "gcc"), "-shared", "-fPIC", "-O2", "-std=gnu11", "-Wall",
            f"-I{headers}", f"-I{sysconfig.get_paths()['include']}", f'-DINNER_LIBRARY="{INNER_LIBRARY}"', f'-DPYTHON_LIBRARY="{soname}"',
            str(GUARD_SOURCE), "-o", str(output), "-ldl", f"-L{libdir}",
            "-Wl,--no-as-needed", f"-l:{soname}", f"-Wl,-rpath,{libdir}", "-Wl,--enable-new-dtags"]


def compile_guard(output: Path) -> Path:
    """Compile ``fmi2_guard.c`` into ``output`` (gcc, or ``$CC``)."""
    command = _guard_command(output)
    if shutil.which(command[0]) is None:
        raise BuildError(f"{command[0]} is not installed: a C compiler is needed to build the "
                         "FMUs' binary (apt-get install gcc)")
    done = subprocess.run(command, capture_output=True, text=True)
    if done.returncode != 0:
        raise BuildError(f"compiling {GUARD_SOURCE.name} failed: {done.stderr.strip()}")
    return output


def _rewrite(fmu: Path, target: Path, workdir: Path, model_name: str) -> None:
    """Copy ``fmu`` to ``target`` with the guard as Linux binary, pythonfmu's
    library patched next to it, sorted entries and fixed timestamps."""
    with zipfile.ZipFile(fmu) as src:
        entries = {info.filename: src.read(info) for info in src.infolist() if not info.is_dir()}
    binary = f"binaries/linux64/{model_name}.so"
    if binary in entries:
        inner = workdir / INNER_LIBRARY
        inner.write_bytes(entries.pop(binary))
        link_libpython(inner)
        entries[f"binaries/linux64/{INNER_LIBRARY}"] = inner.read_bytes()
        entries[binary] = compile_guard(workdir / f"{model_name}.so").read_bytes()
    write_zip(target, entries)


def write_zip(target: Path, entries: Dict[str, bytes]) -> None:
    """An FMU's zip: sorted entries, fixed timestamps, binaries executable
    (the same entries give the same bytes)."""
    with zipfile.ZipFile(target, "w", zipfile.ZIP_DEFLATED) as dst:
        for name in sorted(entries):
            info = zipfile.ZipInfo(name, ZIP_DATE)
            info.compress_type = zipfile.ZIP_DEFLATED
            binary = name.startswith("binaries/")
            info.external_attr = (0o755 if binary else 0o644) << 16
            dst.writestr(info, entries[name])


def build_fmu(model_name: str, dest: Path, force: bool = False,
              script: Optional[os.PathLike] = None) -> Path:
    """Build the FMU ``model_name`` into ``dest`` (skipped when current).

    ``script``: the entry script (default: ``quadload.components``' module of
    ``model_name``); its slave class must be named ``model_name``, and it
    must set the GUID from the digest (``slave.to_xml``) to be skipped when
    current."""
    _, FmuBuilder = _require_pythonfmu()
    from .components.slave import DIGEST_ENV
    dest = Path(dest)
    dest.mkdir(parents=True, exist_ok=True)
    target = dest / f"{model_name}.fmu"
    source = entry_script(model_name, script)
    digest = source_digest(model_name, source)
    if not force and target.exists() and is_current(target, model_name, source):
        return target
    module = source.stem
    with tempfile.TemporaryDirectory(prefix=f"quadload-build-{model_name}-") as tmp:
        tmp = Path(tmp)
        stage = tmp / "stage"
        package = stage / "quadload"
        for path in _embedded_files():
            rel = path.relative_to(paths.PACKAGE_DIR)
            (package / rel).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(path, package / rel)
        script = stage / f"{module}.py"
        shutil.copy2(source, script)
        previous = os.environ.get(DIGEST_ENV)
        os.environ[DIGEST_ENV] = digest
        try:
            built = FmuBuilder.build_FMU(script, dest=tmp / "out", project_files=[package])
        except Exception as exc:
            raise BuildError(f"pythonfmu failed to build {model_name} from {script.name}: {exc}") from exc
        finally:
            if previous is None:
                os.environ.pop(DIGEST_ENV, None)
            else:
                os.environ[DIGEST_ENV] = previous
            sys.modules.pop(module, None)
            while str(stage) in sys.path:  # pythonfmu leaves the script folder on sys.path
                sys.path.remove(str(stage))
        partial = dest / f".{model_name}.fmu.part"
        try:
            _rewrite(Path(built), partial, tmp, model_name)
            os.replace(partial, target)
        finally:
            partial.unlink(missing_ok=True)
    return target


def build_fmus(dest: Optional[Path] = None, models: Optional[Iterable[str]] = None,
               force: bool = False) -> Dict[str, Path]:
    """Build the component FMUs (all by default) into ``dest`` (``fmus/``)."""
    dest = Path(dest) if dest is not None else paths.fmu_dir()
    return {name: build_fmu(name, dest, force) for name in (models or ENTRY_SCRIPTS)}
