"""CasADi functions as compiled C code, built once per machine and cached on disk.

The per-muscle kernels (``nlp.build_muscle_kernel``) do not depend on the model: their code
depends only on the formulation, the curve constants and a few settings, so one compilation
(about 0.1 s each with the system's C compiler) serves every later solve; a kernel changes with
the formulation, the curve set and its options, the activation constants and, for F3/F4, the
uF / uv weight. The library is named after the SHA-256 of its C source, the compiler command and
flags, the CasADi version and the platform, so a changed kernel never loads a stale library.
Where no C compiler works, the CasADi function is used as it is (the same numbers, evaluated by
CasADi's virtual machine, slower).

Cache folder: ``$MRS_COMPILED_DIR``, else ``~/.cache/muscle-redundancy/compiled`` (kept apart
from the muscle-analysis cache, which a user clears for other reasons).
"""

from __future__ import annotations

import functools
import hashlib
import os
import platform
import shlex
import shutil
import subprocess
import sys
import tempfile
import warnings
from pathlib import Path

import casadi as ca

#: compiler flags; part of the library's hash. No floating-point contraction (FMA), so that the
#: compiled code gives CasADi's numbers exactly on every CPU
FLAGS = ("-O2", "-ffp-contract=off", "-fPIC", "-shared")

_HOW_TO = ("set solver.compiled_derivatives = false to skip compiling, CC to choose the "
           "compiler, MRS_COMPILED_DIR to choose the cache folder")


def cache_dir() -> Path:
    env = os.environ.get("MRS_COMPILED_DIR")
    if env:
        return Path(env).expanduser()
    return Path.home() / ".cache" / "muscle-redundancy" / "compiled"


@functools.lru_cache(maxsize=1)
def c_compiler() -> tuple[str, ...] | None:
    """The C compiler command ($CC, which may carry arguments, else cc or gcc on the PATH), or
    None."""
    candidates = [shlex.split(os.environ["CC"])] if os.environ.get("CC") else []
    candidates += [["cc"], ["gcc"]]
    for command in candidates:
        if command and shutil.which(command[0]):
            return (shutil.which(command[0]), *command[1:])
    return None


#: compiler commands that failed in this process: not tried again
_failed: set[tuple[str, ...]] = set()


def compiled(function: ca.Function) -> ca.Function:
    """``function`` as a compiled library (built on first use, then loaded from the cache), or
    ``function`` itself when it cannot be compiled or loaded (one warning per process says
    why). A cached library that does not load is built again once."""
    compiler = c_compiler()
    if compiler is None:
        _warn_once(f"no C compiler found; derivatives are evaluated by CasADi's virtual "
                   f"machine, which is slower ({_HOW_TO})")
        return function
    if compiler in _failed:
        return function
    generator = ca.CodeGenerator(f"{function.name()}.c", {"with_header": False})
    generator.add(function)
    source = generator.dump()
    key = [source, *compiler, *FLAGS, ca.__version__, sys.platform, platform.machine()]
    digest = hashlib.sha256("\n".join(key).encode()).hexdigest()[:24]
    try:
        library = cache_dir() / f"{function.name()}_{digest}.so"
        if not library.is_file():
            _build(compiler, source, library)
        try:
            return ca.external(function.name(), str(library))
        except RuntimeError:  # a corrupt or foreign file under our name: build it again
            _build(compiler, source, library)
            return ca.external(function.name(), str(library))
    except (OSError, RuntimeError, subprocess.SubprocessError) as error:
        _failed.add(compiler)
        detail = getattr(error, "stderr", b"") or b""
        detail = detail.decode(errors="replace").strip().splitlines()[-3:]
        _warn_once(f"compiling the derivative kernels with {' '.join(compiler)} failed "
                   f"({type(error).__name__}{': ' + ' / '.join(detail) if detail else ''}); "
                   f"derivatives are evaluated by CasADi's virtual machine, which is slower "
                   f"({_HOW_TO})")
        return function


def _build(compiler: tuple[str, ...], source: str, library: Path) -> None:
    """Compile into a temporary file beside the library, then rename (atomic: a concurrent
    solve never loads a half-written library)."""
    library.parent.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(dir=library.parent) as tmp:
        c_file = Path(tmp) / "kernel.c"
        c_file.write_text(source)
        built = Path(tmp) / library.name
        subprocess.run(
            [*compiler, *FLAGS, str(c_file), "-o", str(built), "-lm"],
            check=True,
            capture_output=True,
            timeout=120,
        )
        os.replace(built, library)


@functools.cache
def _warn_once(message: str) -> None:
    warnings.warn(message, RuntimeWarning, stacklevel=3)
