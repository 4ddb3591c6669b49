"""Lazy re-exports for the package roots (PEP 562).

Each package root (:mod:`pem`, :mod:`montecarlo`, :mod:`reliability`) re-exports its public
API, and imports a name's module only when the name is first used. So ``import pem`` is cheap,
and so are the entry points that live inside the packages and need little: the command line
(:mod:`reliability.cli`), the pytest plugin (:mod:`montecarlo.pytest_plugin`), and the worker
processes, which import only the modules of their task.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable, Mapping

__all__ = ["lazy_exports"]


def lazy_exports(package: str, namespace: dict, exports: Mapping[str, str]
                 ) -> tuple[Callable[[str], object], Callable[[], list[str]]]:
    """The module ``__getattr__`` and ``__dir__`` of ``package``.

    Parameters
    ----------
    package : str
        The package's name (its ``__name__``).
    namespace : dict
        The package's ``globals()``: a name, once imported, is stored there, so that later
        lookups do not come back to ``__getattr__``.
    exports : mapping of str to str
        Public name -> the submodule that defines it (relative to ``package``).
    """

    def __getattr__(name: str):
        module = exports.get(name)
        if module is None:
            raise AttributeError(f"module {package!r} has no attribute {name!r}")
        value = getattr(importlib.import_module(f".{module}", package), name)
        namespace[name] = value
        return value

    def __dir__() -> list[str]:
        return sorted(set(namespace) | set(exports))

    return __getattr__, __dir__
