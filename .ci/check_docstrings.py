#!/usr/bin/env python
"""Check that every public callable of pymc_birl documents its parameters and its result.

The public API is what the modules export: each ``pymc_birl`` module's ``__all__`` (a
module whose dotted name has a part starting with ``_`` counts only for the names that a
public module re-exports), and, for each exported class, its constructor and its public
methods. For each such callable the check reports, with numpydoc's validation codes:

- ``GL08``: no docstring;
- ``PR01``: a parameter of the signature missing from the ``Parameters`` section (for a
  class, its ``__init__`` parameters, documented in the class docstring or in ``__init__``'s;
  a dataclass or NamedTuple may list its fields under ``Attributes`` instead, the convention
  for result containers);
- ``PR02``: a name in ``Parameters`` that is not a parameter (a stale docstring);
- ``RT01``: no ``Returns`` section in a function that returns a value;
- ``YD01``: no ``Yields`` section in a generator.

Style checks (summary wording, punctuation, section order) are left out on purpose: they
are noise for a reader, while a missing parameter or result is a gap in the API reference.

The check reads the source with :mod:`ast` and parses docstrings with numpydoc's
``NumpyDocString`` (the parser behind ``FunctionDoc`` and ``numpydoc.validate``); it imports
nothing from the package, so it runs in well under a second, needs none of the optional
dependencies (jax, numba, gymnasium, pomdp-py) and cannot be fooled by import side effects.

Methods that implement a framework's interface (pytensor's ``Op.perform``, PyMC's
``astep``, ... in :data:`INTERFACE_METHODS`) in a class with a base class are skipped: their
contract is the framework's documented one. Properties are skipped (numpydoc documents them
as attributes, not callables).

Known debt goes in ``.ci/docstring_todo.txt``, one qualified name a line (``#`` starts a
comment): the callables listed there are not reported, so CI passes while the debt stays
visible. An entry that no longer fails, or no longer exists, is itself an error, so the
list only shrinks.

Usage::

    python .ci/check_docstrings.py            # exit 1 and list the problems, if any
    python .ci/check_docstrings.py --no-todo  # ignore the allow-list: the whole debt
    python .ci/check_docstrings.py --any      # also count public parameters typed ``Any``
    python .ci/check_docstrings.py --write-todo  # rewrite the allow-list to today's offenders
"""

from __future__ import annotations

import argparse
import ast
import sys
import warnings
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path

from numpydoc.docscrape import NumpyDocString

ROOT = Path(__file__).resolve().parent.parent
PACKAGE = "pymc_birl"
TODO_FILE = ROOT / ".ci" / "docstring_todo.txt"

# Framework hooks whose parameters and results the framework documents (pytensor Op and
# COp, PyMC step methods, gymnasium Env): skipped in classes that have a base class.
INTERFACE_METHODS = frozenset(
    {
        # pytensor.graph.op.Op
        "make_node",
        "perform",
        "grad",
        "L_op",
        "R_op",
        "infer_shape",
        "connection_pattern",
        "do_constant_folding",
        "c_code",
        "c_code_cache_version",
        "c_support_code",
        # pymc.step_methods
        "astep",
        "competence",
    }
)

# Decorators after which a function is not a callable of its own (the implementation that
# follows an ``@overload`` is checked instead) or not a callable at all.
_SKIP_DECORATORS = frozenset({"overload", "property", "cached_property", "setter", "deleter"})
_DATACLASS_DECORATORS = frozenset({"dataclass", "dataclass_state"})
_NAMEDTUPLE_BASES = frozenset({"NamedTuple", "typing.NamedTuple"})


@dataclass(frozen=True)
class Problem:
    """One failed check."""

    path: str
    line: int
    qualname: str
    code: str
    message: str

    def __str__(self) -> str:
        return f"{self.path}:{self.line}: {self.qualname}: {self.code} {self.message}"


@dataclass
class _Module:
    name: str
    path: Path
    tree: ast.Module
    # name -> the top-level def or class that defines it here
    defs: dict[str, ast.FunctionDef | ast.AsyncFunctionDef | ast.ClassDef] = field(
        default_factory=dict
    )
    # name -> (module, name) it is imported from
    imports: dict[str, tuple[str, str]] = field(default_factory=dict)
    exports: list[str] | None = None


def _module_name(path: Path, root: Path) -> str:
    parts = list(path.relative_to(root).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def _is_private(modname: str) -> bool:
    return any(part.startswith("_") for part in modname.split("."))


def _literal_all(tree: ast.Module) -> list[str] | None:
    """The module's ``__all__``, if it is a literal list or tuple of strings."""
    for node in tree.body:
        targets: list[ast.expr] = []
        if isinstance(node, ast.Assign):
            targets, value = node.targets, node.value
        elif isinstance(node, ast.AnnAssign) and node.value is not None:
            targets, value = [node.target], node.value
        if any(isinstance(t, ast.Name) and t.id == "__all__" for t in targets):
            try:
                names = ast.literal_eval(value)
            except ValueError:
                return None
            return [str(n) for n in names]
    return None


def _resolve_from(modname: str, is_package: bool, node: ast.ImportFrom) -> str:
    if node.level == 0:
        return node.module or ""
    base = modname.split(".")
    if not is_package:
        base = base[:-1]
    base = base[: len(base) - (node.level - 1)]
    return ".".join(base + ([node.module] if node.module else []))


def load_modules(package_dir: Path) -> dict[str, _Module]:
    """Parse every module of the package."""
    root = package_dir.parent
    modules: dict[str, _Module] = {}
    for path in sorted(package_dir.rglob("*.py")):
        name = _module_name(path, root)
        tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
        mod = _Module(name=name, path=path, tree=tree, exports=_literal_all(tree))
        for node in tree.body:
            if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef | ast.ClassDef):
                mod.defs[node.name] = node
            elif isinstance(node, ast.ImportFrom):
                source = _resolve_from(name, path.name == "__init__.py", node)
                for alias in node.names:
                    mod.imports[alias.asname or alias.name] = (source, alias.name)
        modules[name] = mod
    return modules


def public_objects(
    modules: dict[str, _Module],
) -> Iterator[tuple[_Module, ast.FunctionDef | ast.AsyncFunctionDef | ast.ClassDef]]:
    """Each public def or class once, in the module that defines it."""
    seen: set[tuple[str, str]] = set()
    for mod in modules.values():
        if mod.exports is None or _is_private(mod.name):
            continue
        for export in mod.exports:
            where, name = mod.name, export
            # follow re-exports to the defining module (a chain of `from x import y`)
            for _ in range(10):
                here = modules.get(where)
                if here is None or name in here.defs or name not in here.imports:
                    break
                where, name = here.imports[name]
            here = modules.get(where)
            if here is None or name not in here.defs or (where, name) in seen:
                continue  # a submodule, a constant, or something outside the package
            seen.add((where, name))
            yield here, here.defs[name]


def _decorator_names(node: ast.FunctionDef | ast.AsyncFunctionDef | ast.ClassDef) -> set[str]:
    names = set()
    for dec in node.decorator_list:
        target = dec.func if isinstance(dec, ast.Call) else dec
        if isinstance(target, ast.Attribute):
            names.add(target.attr)
        elif isinstance(target, ast.Name):
            names.add(target.id)
    return names


def signature_params(
    func: ast.FunctionDef | ast.AsyncFunctionDef, *, method: bool = False
) -> list[str]:
    """The parameters a caller passes: ``self``/``cls`` dropped, ``*args`` kept as ``args``."""
    args = func.args
    names = [a.arg for a in args.posonlyargs + args.args]
    if method and "staticmethod" not in _decorator_names(func) and names:
        names = names[1:]
    if args.vararg is not None:
        names.append(args.vararg.arg)
    names += [a.arg for a in args.kwonlyargs]
    if args.kwarg is not None:
        names.append(args.kwarg.arg)
    return names


def _own_nodes(func: ast.FunctionDef | ast.AsyncFunctionDef) -> Iterator[ast.AST]:
    """The nodes of a function's body, not descending into nested functions or classes."""
    stack: list[ast.AST] = list(func.body)
    while stack:
        node = stack.pop()
        yield node
        for child in ast.iter_child_nodes(node):
            if not isinstance(
                child, ast.FunctionDef | ast.AsyncFunctionDef | ast.ClassDef | ast.Lambda
            ):
                stack.append(child)


def result_kind(func: ast.FunctionDef | ast.AsyncFunctionDef) -> str | None:
    """``"yields"`` for a generator, ``"returns"`` for a function with a result, else None.

    The annotation decides when there is one (``-> None`` has no result); without one, a
    ``return`` with a value other than ``None`` does.
    """
    nodes = list(_own_nodes(func))
    if any(isinstance(n, ast.Yield | ast.YieldFrom) for n in nodes):
        return "yields"
    if func.returns is not None:
        text = ast.unparse(func.returns).strip("'\"")
        return None if text in {"None", "NoReturn", "Never", "typing.NoReturn"} else "returns"
    for node in nodes:
        if isinstance(node, ast.Return) and node.value is not None:
            if not (isinstance(node.value, ast.Constant) and node.value.value is None):
                return "returns"
    return None


def _documented(doc: NumpyDocString, section: str) -> list[str]:
    """The names in a parameter-like section (``x, y : int`` is two names; ``*args`` is args)."""
    names = []
    for param in doc[section]:
        for name in param.name.split(","):
            name = name.strip().lstrip("*")
            if name:
                names.append(name)
    return names


def _parse(docstring: str, where: str) -> NumpyDocString | None:
    with warnings.catch_warnings():
        # numpydoc warns about unknown sections; the checks here do not care
        warnings.simplefilter("ignore")
        try:
            return NumpyDocString(docstring)
        except Exception as err:  # numpydoc raises ValueError on malformed sections
            print(f"{where}: cannot parse the docstring: {err}", file=sys.stderr)
            return None


def check_function(
    func: ast.FunctionDef | ast.AsyncFunctionDef,
    qualname: str,
    path: str,
    *,
    method: bool = False,
    params_doc: str | None = None,
) -> list[Problem]:
    """The problems of one function or method.

    ``params_doc`` is a docstring that may hold the Parameters instead (the class docstring
    for ``__init__``).
    """
    problems: list[Problem] = []

    def report(code: str, message: str) -> None:
        problems.append(Problem(path, func.lineno, qualname, code, message))

    docstring = ast.get_docstring(func)
    if func.name == "__init__":
        docstring = "\n\n".join(d for d in (params_doc, docstring) if d)
    if not docstring:
        report("GL08", "no docstring")
        return problems
    doc = _parse(docstring, f"{path}:{func.lineno}")
    if doc is None:
        return problems
    params = signature_params(func, method=method)
    documented = _documented(doc, "Parameters") + _documented(doc, "Other Parameters")
    missing = [p for p in params if p not in documented]
    if missing:
        report("PR01", f"parameters not documented: {', '.join(missing)}")
    unknown = [p for p in _documented(doc, "Parameters") if p not in params]
    # a signature with **kwargs may document the keywords it forwards
    if unknown and func.args.kwarg is None:
        report("PR02", f"documented parameters not in the signature: {', '.join(unknown)}")
    kind = result_kind(func) if func.name != "__init__" else None
    if kind == "returns" and not doc["Returns"]:
        report("RT01", "no Returns section (the function returns a value)")
    elif kind == "yields" and not (doc["Yields"] or doc["Returns"]):
        report("YD01", "no Yields section (the function is a generator)")
    return problems


def _dataclass_fields(cls: ast.ClassDef) -> list[str]:
    fields = []
    for node in cls.body:
        if isinstance(node, ast.AnnAssign) and isinstance(node.target, ast.Name):
            annotation = ast.unparse(node.annotation)
            if "ClassVar" in annotation:
                continue  # a class attribute, not a field
            value = node.value
            if (
                isinstance(value, ast.Call)
                and ast.unparse(value.func).endswith("field")
                and any(
                    k.arg == "init" and isinstance(k.value, ast.Constant) and k.value.value is False
                    for k in value.keywords
                )
            ):
                continue  # field(init=False): not a constructor parameter
            if node.target.id.startswith("_"):
                continue  # a private field (a cache, a state slot): not part of the API
            fields.append(node.target.id)
    return fields


def check_class(cls: ast.ClassDef, qualname: str, path: str) -> list[Problem]:
    """The problems of a class: its docstring, its constructor and its public methods."""
    docstring = ast.get_docstring(cls)
    if not docstring:
        return [Problem(path, cls.lineno, qualname, "GL08", "no docstring")]
    problems: list[Problem] = []
    methods = {n.name: n for n in cls.body if isinstance(n, ast.FunctionDef | ast.AsyncFunctionDef)}
    bases = {ast.unparse(b) for b in cls.bases}
    if "__init__" in methods:
        init = methods["__init__"]
        problems += check_function(
            init, qualname, path, method=True, params_doc=docstring
        )  # reported under the class's name: that is where numpydoc puts them
    elif _DATACLASS_DECORATORS & _decorator_names(cls) or bases & _NAMEDTUPLE_BASES:
        doc = _parse(docstring, f"{path}:{cls.lineno}")
        if doc is not None:
            documented = (
                _documented(doc, "Parameters")
                + _documented(doc, "Other Parameters")
                + _documented(doc, "Attributes")
            )
            missing = [f for f in _dataclass_fields(cls) if f not in documented]
            if missing:
                problems.append(
                    Problem(
                        path,
                        cls.lineno,
                        qualname,
                        "PR01",
                        f"fields not documented (Parameters or Attributes): {', '.join(missing)}",
                    )
                )
    for name, func in methods.items():
        if name.startswith("_") and name != "__call__":
            continue
        if _SKIP_DECORATORS & _decorator_names(func):
            continue
        if bases and name in INTERFACE_METHODS:
            continue
        problems += check_function(func, f"{qualname}.{name}", path, method=True)
    return problems


def check_package(package_dir: Path = ROOT / PACKAGE) -> list[Problem]:
    """Every problem of the package's public callables, before the allow-list."""
    modules = load_modules(package_dir)
    problems: list[Problem] = []
    for mod, node in public_objects(modules):
        path = str(mod.path.relative_to(package_dir.parent))
        qualname = f"{mod.name}.{node.name}"
        if isinstance(node, ast.ClassDef):
            problems += check_class(node, qualname, path)
        elif not _SKIP_DECORATORS & _decorator_names(node):
            problems += check_function(node, qualname, path)
    return sorted(problems, key=lambda p: (p.path, p.line, p.qualname, p.code))


def public_qualnames(package_dir: Path = ROOT / PACKAGE) -> set[str]:
    """The qualified names of every public callable the check looks at."""
    names = set()
    for mod, node in public_objects(load_modules(package_dir)):
        qualname = f"{mod.name}.{node.name}"
        names.add(qualname)
        if isinstance(node, ast.ClassDef):
            names.update(
                f"{qualname}.{n.name}"
                for n in node.body
                if isinstance(n, ast.FunctionDef | ast.AsyncFunctionDef)
            )
    return names


def any_parameters(package_dir: Path = ROOT / PACKAGE) -> list[str]:
    """The public callables' parameters annotated with a bare ``Any``, as ``qualname(param)``."""
    found = []
    for mod, node in public_objects(load_modules(package_dir)):
        qualname = f"{mod.name}.{node.name}"
        funcs: list[tuple[str, ast.FunctionDef | ast.AsyncFunctionDef]] = []
        if isinstance(node, ast.ClassDef):
            funcs += [
                (f"{qualname}.{n.name}", n)
                for n in node.body
                if isinstance(n, ast.FunctionDef | ast.AsyncFunctionDef)
                and (not n.name.startswith("_") or n.name in {"__init__", "__call__"})
            ]
        else:
            funcs.append((qualname, node))
        for name, func in funcs:
            args = func.args
            for arg in args.posonlyargs + args.args + args.kwonlyargs + [args.vararg, args.kwarg]:
                if arg is not None and arg.annotation is not None:
                    if ast.unparse(arg.annotation) in {"Any", "typing.Any"}:
                        found.append(f"{name}({arg.arg})")
    return found


def read_todo(path: Path = TODO_FILE) -> list[str]:
    """The allow-list's qualified names (blank lines and ``#`` comments dropped)."""
    if not path.exists():
        return []
    names = []
    for line in path.read_text(encoding="utf-8").splitlines():
        line = line.split("#", 1)[0].strip()
        if line:
            names.append(line)
    return names


TODO_HEADER = """\
# Public callables whose numpydoc Parameters/Returns sections are still missing, by qualified
# name: `.ci/check_docstrings.py` does not report them. This is debt, not an exemption: document
# the callable and delete its line (the check fails on an entry that passes). Regenerate with
# `python .ci/check_docstrings.py --write-todo`; `--no-todo` shows every problem.
"""


def write_todo(path: Path = TODO_FILE, package_dir: Path = ROOT / PACKAGE) -> int:
    """Rewrite the allow-list with the callables that fail today; return how many."""
    failing = sorted({p.qualname for p in check_package(package_dir)})
    path.write_text(TODO_HEADER + "".join(f"{name}\n" for name in failing), encoding="utf-8")
    return len(failing)


def run(todo: Path | None = TODO_FILE, package_dir: Path = ROOT / PACKAGE) -> list[str]:
    """The error lines: problems not in the allow-list, and allow-list entries gone stale."""
    problems = check_package(package_dir)
    allowed = read_todo(todo) if todo is not None else []
    errors = [str(p) for p in problems if p.qualname not in allowed]
    failing = {p.qualname for p in problems}
    known = public_qualnames(package_dir)
    for name in allowed:
        if name not in known:
            errors.append(f"{todo}: {name}: no such public callable; remove it from the list")
        elif name not in failing:
            errors.append(f"{todo}: {name}: passes now; remove it from the list")
    return errors


def main(argv: Sequence[str] | None = None) -> int:
    """Run the check; print the problems and return 1 if there are any."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--todo", type=Path, default=TODO_FILE, help="the allow-list file")
    parser.add_argument("--no-todo", action="store_true", help="ignore the allow-list")
    parser.add_argument(
        "--any", action="store_true", help="also list the public parameters typed Any"
    )
    parser.add_argument(
        "--write-todo", action="store_true", help="rewrite the allow-list to today's offenders"
    )
    args = parser.parse_args(argv)
    if args.write_todo:
        print(f"{write_todo(args.todo)} callables in {args.todo}")
        return 0
    errors = run(None if args.no_todo else args.todo)
    for line in errors:
        print(line)
    if args.any:
        found = any_parameters()
        for name in found:
            print(f"Any: {name}")
        print(f"{len(found)} public parameters annotated Any")
    if errors:
        print(f"{len(errors)} docstring problems", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
