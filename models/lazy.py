"""Packages whose public names are imported from their modules the first time they are used.

So that importing a package (checking a problem file, ``gbr --help``) loads nothing heavy, such as casadi.
"""

from __future__ import annotations

import sys
from importlib import import_module

__all__ = ["lazy_exports"]


def lazy_exports(package: str, exports: dict[str, str]):
    """``(__getattr__, __dir__)`` for ``package``: each name of ``exports`` is imported from ``package.<its module>`` on first
    use and kept; a name that is its module's own (``"blas": "blas"``) is the module itself."""
    namespace = sys.modules[package].__dict__

    def __getattr__(name):
        if name not in exports:
            raise AttributeError(f"module {package!r} has no attribute {name!r}")
        module = import_module(f"{package}.{exports[name]}")
        value = module if exports[name] == name else getattr(module, name)
        namespace[name] = value
        return value

    def __dir__():
        return sorted(set(namespace) | set(exports))

    return __getattr__, __dir__
