"""scipy's ``linear_sum_assignment``, loaded without the rest of ``scipy.optimize``.

Importing ``scipy.optimize`` imports scipy.linalg, scipy.sparse and every solver: about 0.4 s, 40% of
the imports of a ``process`` run or of a batch worker, paid by every process that starts, for this one
function. The function is the C extension ``scipy.optimize._lsap``'s
(``scipy.optimize.linear_sum_assignment is scipy.optimize._lsap.linear_sum_assignment``), which needs
nothing of the package: loaded on its own it takes a millisecond, and it is the very same function (a
later ``import scipy.optimize`` finds the loaded extension and uses it). Where it cannot be loaded so (a
scipy laid out otherwise), the public import is used.
"""

from __future__ import annotations

import sys
from collections.abc import Callable
from importlib.machinery import EXTENSION_SUFFIXES
from importlib.util import module_from_spec, spec_from_file_location
from pathlib import Path
from typing import Any

__all__ = ["linear_sum_assignment"]

_NAME = "scipy.optimize._lsap"

Assigner = Callable[..., tuple[Any, Any]]


def _standalone() -> Assigner | None:
    """The extension's function, loaded without its package (None where that cannot be done)."""
    loaded = sys.modules.get(_NAME)
    if loaded is not None:
        return getattr(loaded, "linear_sum_assignment", None)
    if "scipy.optimize" in sys.modules:  # imported already: nothing to save
        return None
    try:
        import scipy

        folder = Path(scipy.__file__).parent / "optimize"
        path = next((p for p in (folder / f"_lsap{s}" for s in EXTENSION_SUFFIXES) if p.is_file()), None)
        spec = spec_from_file_location(_NAME, path) if path is not None else None
        if spec is None or spec.loader is None:
            return None
        module = module_from_spec(spec)
        spec.loader.exec_module(module)
    except (ImportError, OSError, AttributeError):
        return None
    sys.modules[_NAME] = module  # what the package's own import of it then finds
    return getattr(module, "linear_sum_assignment", None)


def _load() -> Assigner:
    found = _standalone()
    if found is not None:
        return found
    from scipy.optimize import linear_sum_assignment as public

    function: Assigner = public
    return function


linear_sum_assignment: Assigner = _load()
"""``scipy.optimize.linear_sum_assignment`` (the same function)."""
