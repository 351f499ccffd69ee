"""Generated C, compiled once and cached: same numbers as CasADi's virtual machine."""

from __future__ import annotations

import casadi as ca
import numpy as np

from throwopt import compiled
from throwopt.compiled import compile_function, cpu_identity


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
    left = {path.suffix for path in tmp_path.glob("*throwopt_test_badflags*")}
    assert left <= {".failed"}  # no half-written library: at most the failed native build's mark


def _cpuinfo(tmp_path, name: str, flags: str) -> None:
    lines = []
    for processor in range(2):
        lines += [f"processor\t: {processor}", "model name\t: Some CPU", f"flags\t\t: {flags}", ""]
    (tmp_path / name).write_text("\n".join(lines))


def test_the_cpu_identity_follows_the_model_and_instruction_set(tmp_path) -> None:
    _cpuinfo(tmp_path, "a", "fpu sse2 avx2 fma")
    _cpuinfo(tmp_path, "same", "fpu  sse2 avx2 fma")  # other spacing, the same CPU
    _cpuinfo(tmp_path, "other", "fpu sse2")
    (tmp_path / "none").write_text("processor\t: 0\nbogomips\t: 4000\n")
    first = cpu_identity(tmp_path / "a")
    assert first is not None and first == cpu_identity(tmp_path / "same")
    assert cpu_identity(tmp_path / "other") != first
    assert cpu_identity(tmp_path / "none") is None
    assert cpu_identity(tmp_path / "missing") is None


def test_a_native_library_is_keyed_by_the_cpu(tmp_path, monkeypatch) -> None:
    function = _function("throwopt_test_native")
    generic = compile_function(function, directory=tmp_path, native=False)
    monkeypatch.setattr(compiled, "_IDENTITY", ["cpu-a"])
    native = compile_function(function, directory=tmp_path)
    assert native.compiled and native.library not in (None, generic.library)
    x = np.array([0.3, -1.2, 0.7])
    for got, want in zip(native.function(x), generic.function(x), strict=True):
        np.testing.assert_allclose(np.array(got), np.array(want), rtol=1e-14, atol=1e-14)
    # another CPU never loads it: its own library
    monkeypatch.setattr(compiled, "_IDENTITY", ["cpu-b"])
    other = compile_function(function, directory=tmp_path)
    assert other.library not in (native.library, generic.library) and other.compile_s > 0.0
    # without an identity: the generic build
    monkeypatch.setattr(compiled, "_IDENTITY", [None])
    assert compile_function(function, directory=tmp_path).library == generic.library


def test_a_compiler_without_native_builds_generically(tmp_path, monkeypatch) -> None:
    monkeypatch.setattr(compiled, "NATIVE_FLAG", "--no-such-flag")
    monkeypatch.setattr(compiled, "_ACCEPTS_NATIVE", {})
    monkeypatch.setattr(compiled, "_IDENTITY", ["cpu-a"])
    function = _function("throwopt_test_nonative")
    result = compile_function(function, directory=tmp_path)
    assert result.compiled and compiled._ACCEPTS_NATIVE == {"gcc": False}
    assert result.library == compile_function(function, directory=tmp_path, native=False).library
    assert len(list(tmp_path.glob("*.so"))) == 1


def test_a_native_build_that_failed_is_not_tried_again(tmp_path, monkeypatch) -> None:
    monkeypatch.setattr(compiled, "_IDENTITY", ["cpu-a"])
    monkeypatch.setattr(compiled, "_ACCEPTS_NATIVE", {"gcc": True})
    real_compile = compiled._compile
    native_tries: list[tuple[str, ...]] = []

    def compile_failing_native(name, source, *, flags, **kwargs):
        if compiled.NATIVE_FLAG in flags:
            native_tries.append(flags)
            return None, 0.0  # as gcc failing on this source with -march=native
        return real_compile(name, source, flags=flags, **kwargs)

    monkeypatch.setattr(compiled, "_compile", compile_failing_native)
    function = _function("throwopt_test_nativefails")
    first = compile_function(function, directory=tmp_path)
    assert first.compiled and len(native_tries) == 1 and list(tmp_path.glob("*.failed"))
    again = compile_function(function, directory=tmp_path)
    assert again.library == first.library and len(native_tries) == 1


def test_a_library_that_builds_but_does_not_load_gives_none_with_a_warning(
    tmp_path, caplog
) -> None:
    from throwopt.compiled import load_library

    good, path, _ = load_library(
        "throwopt_test_loads", b"int throwopt_test_one(void) { return 1; }\n", directory=tmp_path
    )
    assert good is not None and path is not None and good.throwopt_test_one() == 1
    # builds as a shared library, but a symbol nothing provides fails at load (dlopen)
    source = (
        b"int no_such_symbol_anywhere(void);\nint f(void) { return no_such_symbol_anywhere(); }\n"
    )
    with caplog.at_level("WARNING", logger="throwopt.compiled"):
        bad, bad_path, _ = load_library(
            "throwopt_test_unloadable", source, directory=tmp_path, fallback="it runs slower"
        )
    assert bad is None and bad_path is None
    assert "loading" in caplog.text and "it runs slower" in caplog.text
