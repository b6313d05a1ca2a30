"""Compiled per-muscle kernels (transcription.compiled): the same numbers as CasADi's virtual
machine, built once into the cache, and a clear fallback when no compiler works."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

from muscle_redundancy.examples.synthetic import make_example
from muscle_redundancy.problem.settings import Settings
from muscle_redundancy.solving.solve import solve
from muscle_redundancy.transcription import compiled as compiled_module
from muscle_redundancy.transcription.compiled import compiled
from muscle_redundancy.transcription.derivatives import derivative_options
from muscle_redundancy.transcription.nlp import build_nlp


@pytest.fixture()
def cache(tmp_path, monkeypatch):
    monkeypatch.setenv("MRS_COMPILED_DIR", str(tmp_path / "compiled"))
    compiled_module._warn_once.cache_clear()
    compiled_module._failed.clear()
    yield tmp_path / "compiled"
    compiled_module._failed.clear()


needs_compiler = pytest.mark.skipif(
    compiled_module.c_compiler() is None, reason="no C compiler on this machine"
)


def _function():
    x = ca.SX.sym("x", 2)
    return ca.Function("kernel_test", [x], [ca.vertcat(ca.exp(x[0]) * x[1], ca.tanh(x[1]))])


@needs_compiler
@pytest.mark.filterwarnings("error::RuntimeWarning")  # a fallback to the VM fails the test
def test_compiled_function_equals_casadis_and_is_built_once(cache):
    function = _function()
    fast = compiled(function)
    assert fast is not function and fast.class_name() == "External"
    libraries = list(cache.glob("kernel_test_*.so"))
    assert len(libraries) == 1
    built = libraries[0].stat().st_mtime_ns
    x = np.array([0.3, -1.2])
    np.testing.assert_allclose(np.array(fast(x)), np.array(function(x)), rtol=1e-15)
    again = compiled(function)  # loaded from the cache, not rebuilt
    assert libraries[0].stat().st_mtime_ns == built
    np.testing.assert_allclose(np.array(again(x)), np.array(function(x)), rtol=1e-15)
    assert not list(cache.glob("tmp*"))  # no half-written build left behind


@needs_compiler
@pytest.mark.filterwarnings("error::RuntimeWarning")
def test_a_corrupt_cached_library_is_built_again(cache):
    function = _function()
    compiled(function)
    (library,) = cache.glob("kernel_test_*.so")
    library.write_bytes(b"not a shared library")
    fast = compiled(function)
    assert fast is not function
    np.testing.assert_allclose(np.array(fast([0.3, -1.2])), np.array(function([0.3, -1.2])))


def test_interpreted_derivatives_build_nothing(cache):
    trial = make_example().trial
    settings = Settings(transcription="trapezoidal", mesh_intervals=10,
                        solver={"compiled_derivatives": False})
    derivative_options(build_nlp(trial, settings))
    assert not cache.exists() or not list(cache.iterdir())


@needs_compiler
def test_each_kernel_variant_is_its_own_library(cache):
    trial = make_example().trial
    for weight in (1e-3, 0.0):
        settings = Settings(transcription="trapezoidal", mesh_intervals=10,
                            extra_control_weight=weight)
        derivative_options(build_nlp(trial, settings))
    assert len(list(cache.glob("*muscle_hessian_*.so"))) == 2
    assert len(list(cache.glob("*muscle_constraint_jacobian_*.so"))) == 1  # no weight in g


def test_without_a_compiler_the_function_is_used_as_it_is(cache, monkeypatch):
    monkeypatch.setattr(compiled_module, "c_compiler", lambda: None)
    function = _function()
    with pytest.warns(RuntimeWarning, match="no C compiler"):
        assert compiled(function) is function


def test_a_failing_compiler_falls_back_with_a_warning(cache, monkeypatch):
    monkeypatch.setattr(compiled_module, "c_compiler", lambda: ("/bin/false",))
    function = _function()
    with pytest.warns(RuntimeWarning, match="compiling the derivative kernels with /bin/false"):
        assert compiled(function) is function
    assert not list(cache.glob("*.so"))
    assert compiled(function) is function  # not tried again in this process


@pytest.mark.parametrize("formulation", ["F3", "rigid"])
def test_compiled_and_virtual_machine_derivatives_give_the_same_solve(cache, formulation):
    trial = make_example().trial
    settings = Settings(formulation=formulation, transcription="trapezoidal", mesh_intervals=30)
    fast = solve(trial, settings)
    if compiled_module.c_compiler() is not None:
        assert list(cache.glob("*muscle_hessian_*.so"))  # the fast solve did use compiled code
    slow = solve(trial, settings.with_changes(solver={"compiled_derivatives": False}))
    assert fast.iterations == slow.iterations
    assert fast.objective == pytest.approx(slow.objective, rel=1e-10)
    np.testing.assert_allclose(
        fast.excitations.to_numpy(), slow.excitations.to_numpy(), rtol=1e-7, atol=1e-9
    )
