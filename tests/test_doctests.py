"""The docstring examples of every module of the distribution run, under the names the package
gives the modules (``quadcosim.core.geo`` for ``core/geo.py``: pyproject's package-dir mapping).

pytest's ``--doctest-modules`` imports files by their path (``core/geo.py`` as ``core.geo``), a
second copy of each module beside the ``quadcosim.*`` one; here every module is imported by its
package name instead, and its examples run with :mod:`doctest`.
"""

from __future__ import annotations

import doctest
import importlib
import subprocess
import sys
import textwrap
import tomllib
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def package_dirs() -> dict[str, Path]:
    """Package name → folder, as pyproject.toml maps them."""
    cfg = tomllib.loads((ROOT / "pyproject.toml").read_text(encoding="utf-8"))
    return {name: ROOT / folder for name, folder in cfg["tool"]["setuptools"]["package-dir"].items()}


def package_modules() -> dict[str, Path]:
    """Every module of the distribution by its import name → its file."""
    modules = {}
    for package, folder in package_dirs().items():
        for path in sorted(folder.glob("*.py")):
            modules[package if path.stem == "__init__" else f"{package}.{path.stem}"] = path
    return modules


MODULES = package_modules()
WITH_EXAMPLES = sorted(name for name, path in MODULES.items() if ">>>" in path.read_text(encoding="utf-8"))


def test_every_package_folder_is_mapped():
    """A folder with an ``__init__.py`` under a mapped one is a package of its own in the mapping
    (else its modules would be missing from the wheel and from these doctests)."""
    dirs = package_dirs()
    mapped = {path.resolve() for path in dirs.values()}
    missing = sorted(
        str(init.parent.relative_to(ROOT))
        for folder in dirs.values()
        for init in folder.glob("*/__init__.py")
        if init.parent.resolve() not in mapped
    )
    assert not missing, f"packages missing from [tool.setuptools.package-dir] in pyproject.toml: {missing}"
    assert len(WITH_EXAMPLES) >= 5  # the finder found the examples


@pytest.mark.parametrize("name", WITH_EXAMPLES)
def test_docstring_examples(name: str) -> None:
    module = importlib.import_module(name)
    assert Path(module.__file__).resolve() == MODULES[name].resolve(), "imported another copy of the module"
    tests = [t for t in doctest.DocTestFinder().find(module, name) if t.examples]
    assert tests, f"{name} has '>>>' in its source but no example doctest finds"
    runner = doctest.DocTestRunner(optionflags=doctest.ELLIPSIS | doctest.NORMALIZE_WHITESPACE)
    report: list[str] = []
    for test in tests:
        runner.run(test, out=report.append)
    results = runner.summarize(verbose=False)
    assert results.failed == 0, "".join(report)


def test_importing_every_module_starts_no_process_and_opens_no_socket():
    """Each module imported in a fresh interpreter in which the project's own code may not start
    a process or touch the network: nothing of the kind may happen at import.

    What a dependency does while it is imported is its own business (fmpy runs ``ldconfig -p``,
    through ctypes.util.find_library): a call is refused when its first caller outside the
    standard library is a file of the project (not of its virtual environment).
    """
    script = textwrap.dedent(
        """
        import importlib, os, socket, subprocess, sys

        ROOT = os.path.realpath(sys.argv[1]) + os.sep
        ENV = os.path.realpath(sys.prefix) + os.sep
        STDLIB = os.path.dirname(os.path.realpath(os.__file__)) + os.sep

        def project_caller():
            frame = sys._getframe(2)
            while frame is not None:
                name = frame.f_code.co_filename
                path = os.path.realpath(name)
                in_stdlib = path.startswith(STDLIB) and "site-packages" not in path
                if not name.startswith("<") and not in_stdlib:
                    return path if path.startswith(ROOT) and not path.startswith(ENV) else None
                frame = frame.f_back
            return None

        def guard(owner, name, what):
            original = getattr(owner, name)

            def call(*args, **kwargs):
                caller = project_caller()
                if caller is not None:
                    raise AssertionError(f"{what} at import time, by {caller}")
                return original(*args, **kwargs)

            setattr(owner, name, call)

        guard(subprocess.Popen, "__init__", "a process started")
        for name in ("fork", "forkpty", "posix_spawn", "posix_spawnp", "system", "execv", "execve"):
            if hasattr(os, name):
                guard(os, name, f"os.{name}")
        for name in ("connect", "connect_ex", "bind", "sendto", "listen"):
            guard(socket.socket, name, f"socket.{name}")
        guard(socket, "getaddrinfo", "socket.getaddrinfo")
        failed = []
        for name in sys.argv[2:]:
            try:
                importlib.import_module(name)
            except BaseException as exc:
                failed.append(f"{name}: {type(exc).__name__}: {exc}")
        print("\\n".join(failed))
        sys.exit(1 if failed else 0)
        """
    )
    proc = subprocess.run([sys.executable, "-I", "-c", script, str(ROOT), *MODULES],
                          capture_output=True, text=True, timeout=120, check=False)  # fmt: skip
    assert proc.returncode == 0, proc.stdout + proc.stderr
