"""Packaging promises: one version everywhere, the conda file pins what the lock file pins."""

import importlib.util
import re
import tomllib
from pathlib import Path

import projmag

ROOT = Path(__file__).resolve().parents[1]


def _load_tool(name):
    spec = importlib.util.spec_from_file_location(name, ROOT / "tools" / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_environment_yml_is_generated_from_the_lock_file():
    assert (ROOT / "environment.yml").read_text() == _load_tool("write_environment").render()


def test_one_version_everywhere():
    pyproject = tomllib.loads((ROOT / "pyproject.toml").read_text())
    citation = (ROOT / "CITATION.cff").read_text()
    assert pyproject["project"]["version"] == projmag.__version__
    assert re.search(r"^version: (\S+)$", citation, re.M).group(1) == projmag.__version__


def test_runtime_dependencies_are_pinned_in_the_lock_file():
    pyproject = tomllib.loads((ROOT / "pyproject.toml").read_text())
    pins = {line.split("==")[0].lower() for line in
            (ROOT / "requirements-lock.txt").read_text().splitlines() if "==" in line}
    for dep in pyproject["project"]["dependencies"]:
        name = re.split(r"[<>=!~ ]", dep, maxsplit=1)[0].lower()
        assert name in pins, f"{name} is a runtime dependency but not in requirements-lock.txt"
