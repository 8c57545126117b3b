"""docs/api.md against what the packages export: every exported name is documented under its package, and every name
the page documents exists (a package's own, or a dotted name from one of its modules)."""

import importlib
import re
from pathlib import Path

import pytest

API = Path(__file__).resolve().parents[1] / "docs" / "api.md"
# A documented object: the name at the start of a backtick span in a table's first column (a call's arguments dropped).
_OBJECT = re.compile(r"`([A-Za-z_][\w.]*)")


def _sections() -> dict:
    """``{package: [names documented in its table's first column]}``."""
    out, package = {}, None
    for line in API.read_text(encoding="utf-8").splitlines():
        heading = re.match(r"## `(\w+)`", line)
        if heading:
            package = heading.group(1)
            out[package] = []
        elif package and line.startswith("| `"):
            first = line.split(" | ")[0]
            out[package] += _OBJECT.findall(first)
    return out


SECTIONS = _sections()


def _resolve(package: str, name: str):
    """The object ``name`` documented under ``package``: ``package.name``, or a dotted ``module.attribute``."""
    if "." not in name:
        return getattr(importlib.import_module(package), name)
    module, _, attribute = name.rpartition(".")
    try:
        return getattr(importlib.import_module(module), attribute)
    except ModuleNotFoundError:  # a dotted method or attribute of an object: Plant.from_model
        owner, _, method = module.rpartition(".")
        return getattr(getattr(importlib.import_module(owner), method), attribute)


def test_the_page_has_the_three_packages():
    assert list(SECTIONS) == ["models", "ocp", "problems"] and all(len(v) > 5 for v in SECTIONS.values())


@pytest.mark.parametrize("package", ["models", "ocp", "problems"])
def test_every_exported_name_is_documented_under_its_package(package):
    exported = importlib.import_module(package).__all__
    missing = [name for name in exported if name not in SECTIONS[package]]
    assert not missing, f"docs/api.md's `{package}` section does not document {missing}"


@pytest.mark.parametrize("package", ["models", "ocp", "problems"])
def test_every_documented_name_exists(package):
    missing = []
    for name in SECTIONS[package]:
        try:
            _resolve(package, name)
        except (AttributeError, ModuleNotFoundError):
            missing.append(name)
    assert not missing, f"docs/api.md documents {missing} under `{package}`, which it does not have"


def test_the_check_sees_a_name_that_is_not_there(monkeypatch):
    monkeypatch.setitem(SECTIONS, "ocp", SECTIONS["ocp"] + ["NoSuchThing"])
    with pytest.raises(AssertionError, match="NoSuchThing"):
        test_every_documented_name_exists("ocp")
