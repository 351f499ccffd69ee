"""Generated C, compiled once and cached: same numbers as CasADi's virtual machine."""

from __future__ import annotations

import casadi as ca
import numpy as np

from throwopt.compiled import compile_function


def _function(name: str = "throwopt_test_fn") -> ca.Function:
    x = ca.SX.sym("x", 3)
    y = ca.vertcat(ca.sin(x[0]) * x[1], ca.exp(x[2]) - x[0] ** 3)
    return ca.Function(name, [x], [y, ca.jacobian(y, x)])


def test_compiled_matches_the_virtual_machine_and_is_cached(tmp_path) -> None:
    function = _function()
    first = compile_function(function, directory=tmp_path)
    assert first.compiled and first.library is not None and first.library.exists()
    assert first.compile_s > 0.0
    rng = np.random.default_rng(3)
    for _ in range(5):
        x = rng.normal(size=3)
        for got, want in zip(first.function(x), function(x), strict=True):
            np.testing.assert_allclose(np.array(got), np.array(want), rtol=1e-14, atol=1e-14)
    again = compile_function(function, directory=tmp_path)
    assert again.library == first.library and again.compile_s == 0.0
    # another function gets another library
    other = compile_function(_function("throwopt_test_other"), directory=tmp_path)
    assert other.library != first.library


def test_without_a_compiler_the_function_still_runs(tmp_path) -> None:
    function = _function("throwopt_test_nocc")
    result = compile_function(function, directory=tmp_path, compiler="no-such-compiler-here")
    assert not result.compiled and result.library is None
    x = np.array([0.1, 0.2, 0.3])
    np.testing.assert_allclose(np.array(result.function(x)[0]), np.array(function(x)[0]))
    assert not list(tmp_path.glob("*.so"))


def test_a_failing_compiler_falls_back(tmp_path) -> None:
    function = _function("throwopt_test_badflags")
    result = compile_function(function, directory=tmp_path, flags=("--no-such-flag",))
    assert not result.compiled
    assert not list(tmp_path.glob("*throwopt_test_badflags*"))  # no half-written library
