"""Build the native editions of the components: ``fmus/<Model>_C.fmu`` (FMI 2.0
co-simulation) and ``fmus/<Model>_fmi3.fmu`` (FMI 3.0), C FMUs without Python.

Every FMU is derived from data, the same way for every model:

* the model's law ``models/<Model>.c`` and the headers it includes;
* the FMI glue ``glue/`` (``fmi2.c`` or ``fmi3.c`` over ``instance.c``);
* ``model_variables.h``, generated (``header.py``) from the variable table of
  the Python FMU, ``variables_of(model)``: same names, value references,
  start values, types and kinds, so nothing can drift;
* ``modelDescription.xml`` (``description.py``) from the same table.

The FMU carries all of it in ``sources/`` (with FMPy's FMI headers and, for
FMI 3, ``buildDescription.xml``) and binaries compiled from exactly those
files for ``linux64`` and, with mingw-w64, ``win64`` (``toolchain.py``). Its
GUID (FMI 3: instantiation token) derives from a digest of everything that
goes in, so a current FMU is not rebuilt and a changed input is detected;
the zip is deterministic (``quadload.build.write_zip``) and written to a
temporary file, then renamed into place.
"""
from __future__ import annotations

import hashlib
import re
import sys
import tempfile
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import Dict, List, Optional, Sequence

from .. import __version__, paths
from ..atomic import write_with
from ..build import BuildError, write_zip
from ..components import registry
from ..tokens import built_token, token
from ..components.variables import Variable
from . import description, header, toolchain
from .description import Model
from .toolchain import Target

NATIVE_DIR = Path(__file__).resolve().parent
GLUE_DIR = NATIVE_DIR / "glue"
MODELS_DIR = NATIVE_DIR / "models"
GENERATED_HEADER = "model_variables.h"


@dataclass(frozen=True)
class Edition:
    name: str                       # "fmi2" | "fmi3"
    fmi_version: str
    suffix: str                     # of the model identifier
    glue: str                       # the API's source in glue/
    fmi_headers: tuple              # FMPy's c-code headers it includes


FMI2 = Edition("fmi2", "2.0", "_C", "fmi2.c",
               ("fmi2Functions.h", "fmi2FunctionTypes.h", "fmi2TypesPlatform.h"))
FMI3 = Edition("fmi3", "3.0", "_fmi3", "fmi3.c",
               ("fmi3Functions.h", "fmi3FunctionTypes.h", "fmi3PlatformTypes.h"))
EDITIONS = {e.name: e for e in (FMI2, FMI3)}


# -- what a model is ---------------------------------------------------------------

def model_names() -> List[str]:
    """Every registered component with a native edition: its C law is
    ``native/models/<Model>.c``."""
    return [name for name, entry in registry.entries().items() if "native" in entry.editions]


def _entry(model: str):
    try:
        return registry.get(model)
    except KeyError as exc:
        raise BuildError(str(exc.args[0])) from None


def variables_of(model: str) -> Sequence[Variable]:
    """The variable table of ``model`` (its registry declaration, shared with
    the Python FMU): the one place the native build reads it."""
    return _entry(model).variables


def description_of(model: str) -> str:
    """The description of the component ``model``."""
    return _entry(model).cls.description


def identifier(model: str, edition: Edition) -> str:
    return model + edition.suffix


def model_source(model: str) -> Path:
    source = MODELS_DIR / f"{model}.c"
    if not source.is_file():
        raise BuildError(f"{source}: the C law of {model} is missing")
    return source


_INCLUDE = re.compile(r'^\s*#\s*include\s+"([^"]+)"', re.M)
_NOTE = re.compile(r"quadload:variable\s+(\w+):\s*(.+?)\s*\*/")


def _local_headers(text: str, found: Dict[str, Path]) -> Dict[str, Path]:
    """The headers of glue/ and models/ that ``text`` includes, transitively."""
    for name in _INCLUDE.findall(text):
        if name in found or name == GENERATED_HEADER:
            continue
        path = next((d / name for d in (MODELS_DIR, GLUE_DIR) if (d / name).is_file()), None)
        if path is not None:
            found[name] = path
            _local_headers(path.read_text(), found)
    return found


def fmi_headers_dir() -> Path:
    """FMPy's ``c-code`` directory with the FMI 2 and 3 headers."""
    import fmpy
    directory = Path(fmpy.__file__).resolve().parent / "c-code"
    wanted = FMI2.fmi_headers + FMI3.fmi_headers
    missing = [h for h in wanted if not (directory / h).is_file()]
    if missing:
        raise BuildError(f"{directory}: FMI headers missing: {', '.join(missing)}")
    return directory


# -- one FMU -----------------------------------------------------------------------

@dataclass(frozen=True)
class Plan:
    """Everything that goes into one native FMU but its GUID."""

    model: Model
    edition: Edition
    targets: Sequence[Target]
    sources: Dict[str, bytes]           # sources/<name>, without the generated header


def plan(model_name: str, edition: Edition, targets: Sequence[Target]) -> Plan:
    source = model_source(model_name)
    text = source.read_text()
    files = {edition.glue: GLUE_DIR / edition.glue, "instance.c": GLUE_DIR / "instance.c",
             source.name: source}
    for path in list(files.values()):
        _local_headers(path.read_text(), files)
    headers = fmi_headers_dir()
    files.update({name: headers / name for name in edition.fmi_headers})
    compiled = (edition.glue, "instance.c", source.name)
    model = Model(model_name, identifier(model_name, edition),
                  f"{description_of(model_name)} (native C edition)", tuple(variables_of(model_name)),
                  compiled, dict(_NOTE.findall(text)))
    return Plan(model, edition, tuple(targets),
                {name: path.read_bytes() for name, path in sorted(files.items())})


def _header(p: Plan, token: Optional[str]) -> str:
    return header.model_variables_h(p.model.name, p.model.identifier, p.model.variables, token,
                                    independent_time=p.edition is FMI3)


def _descriptions(p: Plan, token: str) -> Dict[str, bytes]:
    """``modelDescription.xml`` and, for FMI 3, ``sources/buildDescription.xml``."""
    if p.edition is FMI2:
        return {"modelDescription.xml": description.fmi2_model_description(p.model, token)}
    options = " ".join(toolchain.COMMON_FLAGS[:3])
    return {"modelDescription.xml": description.fmi3_model_description(p.model, token),
            "sources/buildDescription.xml": description.build_description(p.model, options)}


def digest(p: Plan) -> str:
    """Digest of everything that goes into the FMU (the GUID derives from it)."""
    h = hashlib.sha256()
    for part in (p.model.identifier, p.edition.name, __version__,
                 *(t.identity() for t in p.targets), _header(p, None)):
        h.update(part.encode() + b"\0")
    for name, data in sorted(_descriptions(p, "{TOKEN}").items()):
        h.update(name.encode() + b"\0" + data + b"\0")
    builders = sorted(NATIVE_DIR.glob("*.py"))
    for name, data in [*p.sources.items(), *((b.name, b.read_bytes()) for b in builders)]:
        h.update(name.encode() + b"\0" + data + b"\0")
    return h.hexdigest()


def guid(p: Plan) -> str:
    return token(digest(p))


def fmu_entries(p: Plan, token: str) -> Dict[str, bytes]:
    """The FMU's files: description(s), sources, a binary per target."""
    generated = _header(p, token).encode()
    entries = {f"sources/{name}": data for name, data in p.sources.items()}
    entries[f"sources/{GENERATED_HEADER}"] = generated
    entries.update(_descriptions(p, token))
    with tempfile.TemporaryDirectory(prefix=f"quadload-native-{p.model.identifier}-") as tmp:
        work = Path(tmp)
        for name, data in {**p.sources, GENERATED_HEADER: generated}.items():
            (work / name).write_bytes(data)
        # the targets' compilers run side by side (one gcc per core): a first
        # build of a new machine waits for each C FMU about half as long
        with ThreadPoolExecutor(max_workers=max(1, len(p.targets))) as pool:
            binaries = list(pool.map(
                lambda t: toolchain.compile_binary(t, work, p.model.sources,
                                                   p.model.identifier + t.suffix), p.targets))
        for target, data in zip(p.targets, binaries):
            folder = target.fmi2_dir if p.edition is FMI2 else target.fmi3_dir
            entries[f"binaries/{folder}/{p.model.identifier}{target.suffix}"] = data
    return entries


def build_fmu(model: str, edition: Edition, dest: Optional[Path] = None, force: bool = False,
              targets: Optional[Sequence[Target]] = None) -> Path:
    """Build ``<dest>/<Model><suffix>.fmu`` unless the one there is current."""
    dest = Path(dest) if dest is not None else paths.fmu_dir()
    p = plan(model, edition, targets if targets is not None else toolchain.targets())
    target = dest / f"{p.model.identifier}.fmu"
    token = guid(p)
    if not force and built_token(target) == token:
        return target
    toolchain.warn_skipped(p.targets)
    entries = fmu_entries(p, token)
    dest.mkdir(parents=True, exist_ok=True)
    write_with(target, lambda partial: write_zip(partial, entries))
    return target


def expected_guid(model: str, edition: Edition = FMI2,
                  targets: Optional[Sequence[Target]] = None) -> str:
    return guid(plan(model, edition, targets if targets is not None else toolchain.targets()))


def is_current(fmu: Path, model: str, edition: Edition = FMI2) -> bool:
    return built_token(Path(fmu)) == expected_guid(model, edition)


def build_native_fmus(dest: Optional[Path] = None, force: bool = False) -> Dict[str, Path]:
    """Every native edition of every model into ``dest`` (``fmus/``), skipping
    current ones: ``{model identifier: path}``, e.g. ``HorizontalSMC_C``,
    ``HorizontalSMC_fmi3``."""
    targets = toolchain.targets()
    return {identifier(m, e): build_fmu(m, e, dest, force, targets)
            for e in EDITIONS.values() for m in model_names()}


if __name__ == "__main__":
    args = [a for a in sys.argv[1:] if a != "--force"]
    try:
        built = build_native_fmus(Path(args[0]) if args else None, force="--force" in sys.argv[1:])
    except BuildError as exc:
        sys.exit(f"quadload.native.build: {exc}")
    print("\n".join(str(p) for p in built.values()))
