"""Elementary functions that work on plain numbers, NumPy arrays and CasADi symbols alike.

The physics modules call ``math_for(x)`` and get a namespace with ``exp``, ``log``, ``sqrt``,
``tanh``, ``sinh``, ``cosh``, ``asinh`` and ``where``
(an if-else): NumPy's for numbers and arrays, CasADi's for SX/MX/DM. CasADi is
used here only as a symbolic algebra library; no solver is imported.
"""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np

_NUMPY = SimpleNamespace(
    exp=np.exp,
    log=np.log,
    sqrt=np.sqrt,
    tanh=np.tanh,
    sinh=np.sinh,
    cosh=np.cosh,
    asinh=np.arcsinh,
    where=np.where,
)
_CASADI = None


def _casadi_namespace() -> SimpleNamespace:
    global _CASADI
    if _CASADI is None:
        import casadi

        _CASADI = SimpleNamespace(
            exp=casadi.exp,
            log=casadi.log,
            sqrt=casadi.sqrt,
            tanh=casadi.tanh,
            sinh=casadi.sinh,
            cosh=casadi.cosh,
            asinh=casadi.asinh,
            where=casadi.if_else,
        )
    return _CASADI


def is_symbolic(*values) -> bool:
    """True if any value is a CasADi object (SX, MX or DM)."""
    return any(type(v).__module__.startswith("casadi") for v in values)


def math_for(*values) -> SimpleNamespace:
    """The function namespace that fits the values (CasADi if any is a CasADi object)."""
    return _casadi_namespace() if is_symbolic(*values) else _NUMPY
