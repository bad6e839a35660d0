"""The numpydoc check of CI (``.ci/check_docstrings.py``), run in-process with the tests.

The checker reads the sources with ``ast`` and imports nothing from the package, so this takes
well under a second.
"""

import importlib.util
import sys
import textwrap
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent


def _load_checker():
    spec = importlib.util.spec_from_file_location(
        "check_docstrings", ROOT / ".ci" / "check_docstrings.py"
    )
    module = importlib.util.module_from_spec(spec)
    # dataclasses look their module up in sys.modules
    sys.modules[spec.name] = module
    spec.loader.exec_module(module)
    return module


checker = _load_checker()


def test_public_callables_document_parameters_and_returns():
    errors = checker.run()
    assert not errors, "\n".join(
        ["numpydoc sections missing (see .ci/check_docstrings.py):", *errors]
    )


@pytest.fixture
def package(tmp_path):
    """Write a small package and return a function that checks it."""

    def check(source: str, init: str = "from .mod import *\n") -> set[tuple[str, str]]:
        pkg = tmp_path / "pkg"
        pkg.mkdir(exist_ok=True)
        (pkg / "__init__.py").write_text(init)
        (pkg / "mod.py").write_text(textwrap.dedent(source))
        return {(p.qualname, p.code) for p in checker.check_package(pkg)}

    return check


def test_checker_reports_each_kind_of_gap(package):
    problems = package(
        '''
        __all__ = ["undocumented", "no_params", "no_returns", "stale", "gen", "ok", "Box", "Rec"]

        from dataclasses import dataclass

        def undocumented(x):
            return x

        def no_params(x, *, y=1):
            """Summary.

            Returns
            -------
            int
            """
            return x

        def no_returns(x) -> int:
            """Summary.

            Parameters
            ----------
            x : int
            """
            return x

        def stale(x) -> None:
            """Summary.

            Parameters
            ----------
            x, z : int
            """

        def gen():
            """Summary."""
            yield 1

        def ok(x, *args, **kwargs) -> None:
            """Summary.

            Parameters
            ----------
            x : int
            *args, **kwargs
                Passed on.
            """

        def _private(x):
            return x

        class Box:
            """A box.

            Parameters
            ----------
            size : int
            """

            def __init__(self, size, colour):
                self.size = size

            def grow(self, by: int) -> "Box":
                """Grow."""
                return self

            @property
            def volume(self):
                return self.size**3

        @dataclass
        class Rec:
            """A record.

            Attributes
            ----------
            a : int
            """

            a: int
            b: float
        '''
    )
    assert problems == {
        ("pkg.mod.undocumented", "GL08"),
        ("pkg.mod.no_params", "PR01"),
        ("pkg.mod.no_returns", "RT01"),
        ("pkg.mod.stale", "PR02"),
        ("pkg.mod.gen", "YD01"),
        ("pkg.mod.Box", "PR01"),
        ("pkg.mod.Box.grow", "PR01"),
        ("pkg.mod.Box.grow", "RT01"),
        ("pkg.mod.Rec", "PR01"),
    }


def test_allow_list_hides_known_debt_and_flags_stale_entries(tmp_path):
    pkg = tmp_path / "pkg"
    pkg.mkdir()
    (pkg / "__init__.py").write_text(
        textwrap.dedent(
            '''
            __all__ = ["f", "g"]

            def f(x):
                """No sections."""
                return x

            def g() -> None:
                """Nothing to document."""
            '''
        )
    )
    todo = tmp_path / "todo.txt"
    todo.write_text("# debt\npkg.f  # an inline comment\n")
    assert checker.run(todo, pkg) == []
    todo.write_text("pkg.f\npkg.g\npkg.gone\n")
    errors = checker.run(todo, pkg)
    assert len(errors) == 2
    assert "pkg.g: passes now" in errors[0] + errors[1]
    assert "pkg.gone: no such public callable" in errors[0] + errors[1]
