"""CasADi functions as compiled C code, built once per machine and cached on disk.

The per-muscle kernels (``nlp.build_muscle_kernel``) do not depend on the model: their code
depends only on the formulation, the curve constants and a few settings, so one compilation
(about 0.2 s each with the system's C compiler) serves every later solve. The library is named
after the SHA-256 of its C source and the compiler command, so a changed kernel never loads a
stale library. Where no C compiler works, the CasADi function is used as it is (the same
numbers, evaluated by CasADi's virtual machine, slower).

Cache folder: ``$MRS_COMPILED_DIR``, else ``~/.cache/muscle-redundancy/compiled`` (kept apart
from the muscle-analysis cache, which a user clears for other reasons).
"""

from __future__ import annotations

import functools
import hashlib
import os
import shutil
import subprocess
import tempfile
import warnings
from pathlib import Path

import casadi as ca

#: compiler flags; part of the library's hash
FLAGS = ("-O2", "-fPIC", "-shared")


def cache_dir() -> Path:
    env = os.environ.get("MRS_COMPILED_DIR")
    if env:
        return Path(env).expanduser()
    return Path.home() / ".cache" / "muscle-redundancy" / "compiled"


@functools.lru_cache(maxsize=1)
def c_compiler() -> str | None:
    """The C compiler to use ($CC, else cc or gcc on the PATH), or None."""
    for name in (os.environ.get("CC"), "cc", "gcc"):
        if name and shutil.which(name):
            return shutil.which(name)
    return None


def compiled(function: ca.Function) -> ca.Function:
    """``function`` as a compiled library (built on first use, then loaded from the cache), or
    ``function`` itself when it cannot be compiled (a warning says why, once per reason)."""
    compiler = c_compiler()
    if compiler is None:
        _warn_once("no C compiler found (set CC); derivatives are evaluated by CasADi's "
                   "virtual machine, which is slower")
        return function
    generator = ca.CodeGenerator(f"{function.name()}.c", {"with_header": False})
    generator.add(function)
    source = generator.dump()
    digest = hashlib.sha256(
        "\n".join([source, compiler, *FLAGS, ca.__version__]).encode()
    ).hexdigest()[:24]
    library = cache_dir() / f"{function.name()}_{digest}.so"
    try:
        if not library.is_file():
            _build(compiler, source, library)
        return ca.external(function.name(), str(library))
    except (OSError, RuntimeError, subprocess.SubprocessError) as error:
        _warn_once(f"compiling {function.name()} failed ({error}); derivatives are evaluated "
                   "by CasADi's virtual machine, which is slower")
        return function


def _build(compiler: str, source: str, library: Path) -> None:
    """Compile into a temporary file beside the library, then rename (atomic: a concurrent
    solve never loads a half-written library)."""
    library.parent.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(dir=library.parent) as tmp:
        c_file = Path(tmp) / "kernel.c"
        c_file.write_text(source)
        built = Path(tmp) / library.name
        subprocess.run(
            [compiler, *FLAGS, str(c_file), "-o", str(built), "-lm"],
            check=True,
            capture_output=True,
            timeout=120,
        )
        os.replace(built, library)


@functools.cache
def _warn_once(message: str) -> None:
    warnings.warn(message, RuntimeWarning, stacklevel=3)
