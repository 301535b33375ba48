"""cantools' database layer without cantools' package start-up.

``import cantools`` runs ``cantools/__init__.py``, which imports ``cantools.tester`` and with it
python-can, whose ``can.io`` imports asammdf, pandas and sympy: about 1 s of CPU (measured, issue
15) before a single DBC is parsed, for a CAN log that may be candump text. The DBC parser itself
(``cantools.database``) needs none of that (0.05 s).

`database()` returns the ``cantools.database`` module. When cantools is not imported yet, it
registers the ``cantools`` package object *without running its ``__init__``* and imports only the
``cantools.database`` subpackage; the first access to any other attribute of ``cantools``
(``cantools.tester``, ``cantools.__version__``, ``from cantools import logreader``) runs the real
``__init__`` into that same module object, so code that needs the whole package still gets it
(PEP 562 module ``__getattr__``). When cantools is already imported, it is used as it is.
"""
from __future__ import annotations

import importlib
import importlib.util
import sys
import threading

_lock = threading.Lock()


def database():
    """The ``cantools.database`` module (see the module doc for how it is imported)."""
    mod = sys.modules.get("cantools")
    if mod is None:
        with _lock:
            mod = sys.modules.get("cantools")
            if mod is None:
                spec = importlib.util.find_spec("cantools")
                if spec is None or spec.loader is None:  # pragma: no cover - a dependency
                    raise ImportError("cantools is not installed")
                mod = importlib.util.module_from_spec(spec)

                def __getattr__(name, _mod=mod, _spec=spec):
                    # first use of the rest of the package: run its real __init__ (once)
                    with _lock:
                        if _mod.__dict__.pop("__getattr__", None) is not None:
                            _spec.loader.exec_module(_mod)
                    try:
                        return _mod.__dict__[name]
                    except KeyError:
                        raise AttributeError(f"module 'cantools' has no attribute {name!r}") from None

                mod.__getattr__ = __getattr__
                sys.modules["cantools"] = mod
    return importlib.import_module("cantools.database")
