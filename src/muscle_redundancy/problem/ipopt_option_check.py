"""Whether IPOPT takes an option passed through ``settings.solver.options``, checked when the
settings are made, before any input is read or any problem built.

IPOPT checks its options when a solver is created, and CasADi then raises a RuntimeError that
does not name the option when its type is wrong ("type mismatch"), while IPOPT prints its
explanation of a value out of range (through CasADi, to Python's ``sys.stdout``). So each
option is tried alone, on a one-variable problem whose solver is created and never run (1-10
ms, remembered per name and value), with that output captured, and the answer is one sentence
naming the option. Options that make IPOPT touch files or print on creation (``output_file``,
``option_file_name``, ``print_options_documentation``) are only checked for being text, and no
``ipopt.opt`` of the current folder is read. It lives with the settings (the problem's data),
not the solving layer: it only asks CasADi's IPOPT whether it takes a value.
"""

from __future__ import annotations

import contextlib
import functools
import io
import re

#: Options IPOPT acts on when a solver is created (a file opened or read, its documentation
#: printed): not tried, since trying would truncate the user's file or flood the terminal.
ACTED_ON_AT_CREATION = ("output_file", "option_file_name", "print_options_documentation")

#: CasADi's type assertions for an option's value, in words
_EXPECTED = {"is_double": "a number", "is_int": "an integer", "is_string": "a text value"}

IPOPT_OPTIONS_DOCUMENTATION = "https://coin-or.github.io/Ipopt/OPTIONS.html"


def ipopt_option_problem(name: str, value: object) -> str | None:
    """None when IPOPT takes ``name = value``; else what is wrong, in one sentence naming the
    option (and, where IPOPT says it, which values it takes)."""
    if name in ACTED_ON_AT_CREATION:
        if isinstance(value, str):
            return None
        return f"IPOPT's option {name!r} takes a text value, got {value!r}"
    return _tried(name, type(value).__name__, value)


@functools.lru_cache(maxsize=256)
def _tried(name: str, type_name: str, value: object) -> str | None:
    import casadi as ca

    x = ca.MX.sym("x")
    # option_file_name "": IPOPT would read ./ipopt.opt otherwise (whose output_file it would
    # truncate, and whose errors it would blame on this option)
    options = {"ipopt": {"print_level": 0, "sb": "yes", "option_file_name": "", name: value},
               "print_time": False}
    printed = io.StringIO()
    # CasADi hands IPOPT's printing to Python's sys.stdout
    with contextlib.redirect_stdout(printed):
        try:
            ca.nlpsol("option_check", "ipopt", {"x": x, "f": x**2}, options)
        except RuntimeError as error:
            failure = str(error)
        else:
            failure = None
    if failure is None:
        return None
    if "No such IPOPT option" in failure:
        return (
            f"IPOPT has no option {name!r} (check its spelling against IPOPT's list: "
            f"{IPOPT_OPTIONS_DOCUMENTATION})"
        )
    mismatch = re.search(r'Assertion "(is_\w+)\(\)" failed', failure)
    if mismatch:
        expected = _EXPECTED.get(mismatch.group(1), "another type of value")
        return f"IPOPT's option {name!r} takes {expected}, got {value!r}"
    said = _ipopt_explanation(printed.getvalue())
    return f"IPOPT refused {name} = {value!r}" + (f": {said}" if said else "")


def _ipopt_explanation(text: str) -> str:
    """IPOPT's printed explanation of a refused value, on one line (its option's description
    and valid settings or range)."""
    lines = [line.strip().replace(" Check the option documentation.", "")
             for line in text.splitlines()]
    kept = [line for line in lines
            if line and not line.startswith(("###", "Category:", "Default:"))]
    return "; ".join(kept)[:600]
