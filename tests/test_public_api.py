"""The documented library API (issue 17 item 6): every name in ``calib.__all__``
resolves to the object of the module that defines it, ``import calib`` alone does
not import the numerical stack, and the CLI and the report use that API only (read
from their source with ``ast``, so an import inside a function counts too)."""

from __future__ import annotations

import ast
import importlib
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path

import pytest

import calib

PACKAGE = Path(calib.__file__).parent

#: what each layer may import of calib besides the public names (``from calib import``)
#: and its own package: the report draws records (calib.record) and writes files
#: through calib.atomic (stdlib only, below everything)
ALLOWED = {"cli": ("calib.cli",), "report": ("calib.report", "calib.record", "calib.atomic")}


def _imports(source: str, package: str,
             skip_type_checking: bool = False) -> Iterator[tuple[int, str, list[str]]]:  # fmt: skip
    """(line, absolute module, names) of every import in ``source`` (of a module of
    ``package``), nested ones included, relative ones resolved."""

    def walk(node: ast.AST) -> Iterator[ast.AST]:
        for child in ast.iter_child_nodes(node):
            if (
                skip_type_checking
                and isinstance(child, ast.If)
                and "TYPE_CHECKING" in (ast.unparse(child.test))
            ):
                for other in child.orelse:
                    yield other
                    yield from walk(other)
                continue
            yield child
            yield from walk(child)

    for node in walk(ast.parse(source)):
        if isinstance(node, ast.Import):
            for a in node.names:
                yield node.lineno, a.name, []
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                parts = package.split(".")
                parts = parts[: len(parts) - node.level + 1]
                base = ".".join([*parts, base] if base else parts)
            yield node.lineno, base, [a.name for a in node.names]


def _violations(source: str, package: str, allowed: tuple[str, ...]) -> list[str]:
    """Imports of non-public calib modules, or of names ``calib`` does not export."""
    bad = []
    for line, module, names in _imports(source, package):
        if module == "calib":
            bad += [f"{line}: calib.{n} is not public" for n in names if n not in calib.__all__]
        elif module.startswith("calib.") and not any(
            module == a or module.startswith(a + ".") for a in allowed
        ):
            bad.append(f"{line}: imports {module} (use the names of calib.__all__)")
    return bad


def _modules(layer: str) -> Iterator[tuple[Path, str, str]]:
    """(path, its package, its source) of every module of ``calib.<layer>``."""
    for path in sorted((PACKAGE / layer).rglob("*.py")):
        package = ".".join(path.relative_to(PACKAGE.parent).parent.parts)
        yield path.relative_to(PACKAGE.parent), package, path.read_text(encoding="utf-8")


@pytest.mark.parametrize("layer", sorted(ALLOWED))
def test_the_cli_and_the_report_import_only_the_public_api(layer):
    bad = [
        f"{path}:{v}"
        for path, package, source in _modules(layer)
        for v in _violations(source, package, ALLOWED[layer])
    ]
    assert not bad, "\n".join(bad)


def test_the_import_rule_refuses_a_nested_a_relative_and_a_private_import():
    source = (
        "from calib import History, evidence\n"
        "from calib.cli.jsonout import dumps\n"
        "def f():\n    from ..jobs import calibrate\n    import calib.io.load\n"
    )
    assert _violations(source, "calib.cli", ALLOWED["cli"]) == [
        "1: calib.evidence is not public",
        "4: imports calib.jobs (use the names of calib.__all__)",
        "5: imports calib.io.load (use the names of calib.__all__)",
    ]


def _jobs_imports(source: str, package: str) -> list[str]:
    """Run-time imports of calib.jobs, directly or through a public name of it."""
    out = []
    for line, module, names in _imports(source, package, skip_type_checking=True):
        public = names if module == "calib" else []
        via = [n for n in public if calib._API.get(n, "").startswith("calib.jobs.")]
        if module.startswith("calib.jobs") or via:
            out.append(f"{line}: {module} {via or names}")
    return out


def test_the_report_path_does_not_import_the_jobs():
    """Data flow io -> estimators -> file -> validation -> report: the evidence the report
    draws is made from the results the jobs pass in (type hints aside), not by the jobs."""
    bad = [
        f"{path}:{v}"
        for layer in ("evidence", "report")
        for path, package, source in _modules(layer)
        for v in _jobs_imports(source, package)
    ]
    assert not bad, bad
    typed = (
        "if TYPE_CHECKING:\n    from calib.jobs.calibrate import X\nfrom calib import rollback\n"
    )
    assert _jobs_imports(typed, "calib.evidence") == ["3: calib ['rollback']"]


def test_every_name_is_the_object_of_the_module_the_table_names():
    for name, module in calib._API.items():
        assert getattr(calib, name) is getattr(importlib.import_module(module), name), name


def test_every_public_name_resolves():
    from calib.jobs.calibrate import calibrate
    from calib.model.params import ParameterFile
    from calib.sim.simulate import simulate

    for name in calib.__all__:
        assert getattr(calib, name) is not None, name
    assert calib.calibrate is calibrate and calib.simulate is simulate
    assert calib.ParameterFile is ParameterFile
    assert set(dir(calib)) == set(calib.__all__)


def test_the_result_types_are_public():
    """The types that pass between packages (docs/architecture.md) are in the API."""
    from calib.estimators.api import estimate
    from calib.estimators.fitted import NotFittedError
    from calib.estimators.parameters import Parameter
    from calib.estimators.result import Estimate

    assert estimate.__annotations__["return"] in ("Estimate", Estimate)
    assert calib.Estimate is Estimate and calib.NotFittedError is NotFittedError
    assert issubclass(calib.NotFittedError, AttributeError)
    assert calib.Parameter is Parameter


def test_an_unknown_name_is_an_attribute_error():
    try:
        calib.nope  # noqa: B018
    except AttributeError as exc:
        assert "nope" in str(exc)
    else:
        raise AssertionError("calib.nope resolved")


def test_import_calib_is_cheap():
    code = (
        "import sys, calib; "
        "print(sorted(m for m in ('numba', 'scipy', 'pandas') if m in sys.modules))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"
