"""Write the local intersphinx inventories that let the docs build offline.

CI reaches package registries only, so the docs cannot download other projects'
``objects.inv``. ``docs/conf.py`` lists, for every project, its real inventory URL first and
the file this script writes second; intersphinx uses the first location that loads.

The script

1. finds every cross-reference the docs make into one of these projects: Sphinx roles
   (``:func:`numpy.allclose```, ``{class}`arviz.InferenceData```, with or without ``~`` and
   an explicit title) in ``docs/`` and in the docstrings of ``pymc_birl/``, and the names in
   numpydoc "See Also" sections, which numpydoc turns into references;
2. imports each object from the installed package, to be sure it exists and to learn
   whether it is a module, class, exception, function, method, property or data;
3. writes one ``docs/_inventories/<project>.inv`` (Sphinx inventory format 2) per project,
   with each object under the URL its project's documentation really gives it.

A reference whose object cannot be imported, or whose project has no rule for that kind of
object, is an error: add a rule below (after checking the page exists) or reference a
different object. Run from anywhere::

    python docs/_inventories/make_inventories.py           # rewrite the inventories
    python docs/_inventories/make_inventories.py --check   # exit 1 if they are out of date
"""

from __future__ import annotations

import argparse
import importlib
import inspect
import re
import sys
import zlib
from collections.abc import Callable
from importlib.metadata import PackageNotFoundError
from importlib.metadata import version as dist_version
from pathlib import Path

HERE = Path(__file__).resolve().parent
DOCS = HERE.parent
ROOT = DOCS.parent
SOURCES = [DOCS, ROOT / "pymc_birl"]
SKIP_DIRS = {"_build", "generated", "_inventories", "jupyter_execute", "__pycache__"}

ROLES = "class|func|meth|attr|mod|data|obj|exc|const|property"
# :role:`target`, :py:role:`~target`, :role:`title <target>`; MyST {role}`...` alike.
ROLE_RE = re.compile(
    r"(?::(?:py:)?(?:" + ROLES + r"):|\{(?:py:)?(?:" + ROLES + r")\})"
    r"`(?:[^`<]*<)?[~!]?([A-Za-z_][\w.]*)>?`"
)
SEE_ALSO_RE = re.compile(r"^(\s*)See Also\n\1-{8,}\n((?:\1.*\n|\s*\n)*)", re.M)


# --------------------------------------------------------------------------- URL rules
# Each rule gets the object's full name and its role and returns the page (relative to the
# project's root URL, with the anchor) or None when the project's documentation has no page
# for it that we know of. The patterns come from the projects' own documentation sources
# (autosummary :toctree: folders); a new kind of object needs its page checked first.
def _numpy(name: str, role: str) -> str | None:
    if role == "py:module":
        return None
    if name == "numpy.random.default_rng" or name == "numpy.random.Generator":
        return f"reference/random/generator.html#{name}"
    if name.startswith("numpy.random.Generator."):
        return f"reference/random/generated/{name}.html#{name}"
    if name.startswith("numpy.random."):
        return None
    return f"reference/generated/{name}.html#{name}"


def _scipy(name: str, role: str) -> str | None:
    if role == "py:module":
        return None
    return f"reference/generated/{name}.html#{name}"


def _xarray(name: str, role: str) -> str | None:
    if role == "py:module":
        return None
    return f"generated/{name}.html#{name}"


def _arviz(name: str, role: str) -> str | None:
    if role == "py:module":
        return None
    return f"api/generated/{name}.html#{name}"


# PyMC documents its top-level names in several folders: distributions under
# api/distributions/generated/, the samplers, step methods, find_MAP and variational
# inference under api/generated/ (docs/source/api/{samplers,tuning,vi}.rst). Other top-level
# names have moved between versions, so they are not guessed.
_PYMC_API_GENERATED = {
    "Model",
    "modelcontext",
    "sample",
    "sample_prior_predictive",
    "sample_posterior_predictive",
    "draw",
    "init_nuts",
    "NUTS",
    "HamiltonianMC",
    "Metropolis",
    "Slice",
    "CompoundStep",
    "DEMetropolisZ",
    "find_MAP",
    "find_hessian",
    "fit",
    "ADVI",
    "FullRankADVI",
    "MeanField",
    "FullRank",
    "sample_approx",
}


def _pymc(name: str, role: str) -> str | None:
    parts = name.split(".")
    if len(parts) < 2:
        return None
    top = parts[1]
    import pymc

    obj = getattr(pymc, top, None)
    if inspect.isclass(obj) and issubclass(obj, pymc.distributions.Distribution):
        return f"api/distributions/generated/{name}.html#{name}"
    if top in _PYMC_API_GENERATED:
        return f"api/generated/{name}.html#{name}"
    return None


# PyTensor's library pages document whole modules (``automodule :members:`` or explicit
# directives), one page per module (doc/library/...).
_PYTENSOR_PAGES = {
    "pytensor.gradient": "library/gradient.html",
    "pytensor.graph.op": "library/graph/op.html",
    "pytensor.compile.function": "library/compile/function.html",
    "pytensor.compile.mode": "library/compile/mode.html",
}


def _pytensor(name: str, role: str) -> str | None:
    for module, page in _PYTENSOR_PAGES.items():
        if name.startswith(module + ".") and name.count(".") >= module.count(".") + 1:
            return f"{page}#{name}"
    return None


def _python(name: str, role: str) -> str | None:
    module = name.split(".")[0]
    if role == "py:module":
        return f"library/{module}.html#module-{module}"
    return f"library/{module}.html#{name}"


# project name in conf.py -> (top-level import names, distribution for the version, rule)
PROJECTS: dict[str, tuple[tuple[str, ...], str | None, Callable[[str, str], str | None]]] = {
    "python": (
        ("fractions", "random", "functools", "itertools", "pathlib", "typing"),
        None,
        _python,
    ),
    "numpy": (("numpy",), "numpy", _numpy),
    "scipy": (("scipy",), "scipy", _scipy),
    "xarray": (("xarray",), "xarray", _xarray),
    "arviz": (("arviz",), "arviz", _arviz),
    "pymc": (("pymc",), "pymc", _pymc),
    "pytensor": (("pytensor",), "pytensor", _pytensor),
}

# Short names the docs use that stand for a full one (``np.ndarray`` in a "See Also").
ALIASES = {"np": "numpy", "sp": "scipy", "pm": "pymc", "pt": "pytensor.tensor", "az": "arviz"}


# --------------------------------------------------------------------------- finding refs
def _source_files() -> list[Path]:
    files = []
    for base in SOURCES:
        for path in sorted(base.rglob("*")):
            if any(part in SKIP_DIRS for part in path.relative_to(base).parts):
                continue
            if path.suffix in (".md", ".rst", ".py") and path.is_file():
                if path.resolve() == Path(__file__).resolve():
                    continue
                files.append(path)
    return files


def _see_also_names(text: str) -> list[str]:
    names = []
    for match in SEE_ALSO_RE.finditer(text):
        for line in match.group(2).splitlines():
            head = line.split(":")[0]
            for item in head.split(","):
                item = item.strip().strip("`").lstrip("~")
                if re.fullmatch(r"[A-Za-z_][\w.]*", item):
                    names.append(item)
    return names


def find_references() -> dict[str, list[str]]:
    """External targets referenced by the docs, each with the files that reference it."""
    tops = {top: project for project, (tops, _, _) in PROJECTS.items() for top in tops}
    found: dict[str, list[str]] = {}
    for path in _source_files():
        text = path.read_text(encoding="utf-8")
        names = ROLE_RE.findall(text) + _see_also_names(text)
        for name in names:
            first, _, rest = name.partition(".")
            if first in ALIASES:
                name = ALIASES[first] + ("." + rest if rest else "")
            if name.split(".")[0] in tops:
                found.setdefault(name, [])
                rel = str(path.relative_to(ROOT))
                if rel not in found[name]:
                    found[name].append(rel)
    return found


# --------------------------------------------------------------------------- objects
def resolve(name: str) -> tuple[object, str]:
    """Import ``name`` and return the object and its Sphinx role (``py:class`` ...)."""
    parts = name.split(".")
    for i in range(len(parts), 0, -1):
        try:
            obj = importlib.import_module(".".join(parts[:i]))
        except ImportError:
            continue
        parent = None
        for attr in parts[i:]:
            parent, obj = obj, getattr(obj, attr)
        break
    else:
        raise ImportError(name)
    if inspect.ismodule(obj):
        return obj, "py:module"
    if inspect.isclass(obj):
        return obj, "py:exception" if issubclass(obj, BaseException) else "py:class"
    if inspect.isclass(parent):
        static = inspect.getattr_static(parent, parts[-1])
        if isinstance(static, property):
            return obj, "py:property"
        if isinstance(static, classmethod | staticmethod) or callable(obj):
            return obj, "py:method"
        return obj, "py:attribute"
    if callable(obj):
        return obj, "py:function"
    return obj, "py:data"


def build_entries(refs: dict[str, list[str]]) -> tuple[dict[str, list[tuple]], list[str]]:
    tops = {top: project for project, (tops, _, _) in PROJECTS.items() for top in tops}
    entries: dict[str, list[tuple]] = {project: [] for project in PROJECTS}
    errors = []
    for name in sorted(refs):
        project = tops[name.split(".")[0]]
        where = ", ".join(refs[name])
        try:
            _, role = resolve(name)
        except (ImportError, AttributeError):
            errors.append(f"{name} (in {where}): not found in the installed {project}")
            continue
        uri = PROJECTS[project][2](name, role)
        if uri is None:
            errors.append(
                f"{name} (in {where}): {project} has no known page for this {role}; add a "
                "rule to make_inventories.py after checking the page exists"
            )
            continue
        entries[project].append((name, role, uri))
    return entries, errors


def inventory_bytes(project: str, entries: list[tuple]) -> bytes:
    dist = PROJECTS[project][1]
    if dist is None:
        release = f"{sys.version_info.major}.{sys.version_info.minor}"
    else:
        try:
            release = dist_version(dist)
        except PackageNotFoundError:
            release = ""
    header = (
        "# Sphinx inventory version 2\n"
        f"# Project: {project}\n"
        f"# Version: {release}\n"
        "# The remainder of this file is compressed using zlib.\n"
    ).encode()
    # "-" as display name: the object's name itself.
    lines = "".join(f"{name} {role} 1 {uri} -\n" for name, role, uri in sorted(entries))
    return header + zlib.compress(lines.encode(), 9)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--check", action="store_true", help="compare with the files on disk, write nothing"
    )
    args = parser.parse_args(argv)
    refs = find_references()
    entries, errors = build_entries(refs)
    for err in errors:
        print("error:", err, file=sys.stderr)
    if errors:
        return 1
    stale = []
    for project in PROJECTS:
        path = HERE / f"{project}.inv"
        data = inventory_bytes(project, entries[project])
        old = path.read_bytes() if path.exists() else b""
        # the version line may differ between environments; compare the objects only
        if not path.exists() or _objects(old) != _objects(data):
            stale.append(path.name)
            if not args.check:
                path.write_bytes(data)
        print(f"{project}: {len(entries[project])} objects")
    if args.check and stale:
        print("out of date: " + ", ".join(stale) + " (rerun without --check)", file=sys.stderr)
        return 1
    return 0


def _objects(data: bytes) -> bytes:
    if not data:
        return b""
    lines = data.split(b"\n", 4)
    return zlib.decompress(lines[4]) if len(lines) == 5 else b""


if __name__ == "__main__":
    sys.exit(main())
