"""TOPP-RA is an optional extra (``tuning``): without it, what needs it says how to install it,
and the planner benchmark reports its plans and skips only the comparison."""

from __future__ import annotations

import sys

import pytest

from throwopt.benchmarks.plan import _toppra_comparison
from throwopt.errors import ConfigError
from throwopt.experiment import tuning


@pytest.fixture
def without_toppra(monkeypatch: pytest.MonkeyPatch) -> None:
    # a None entry makes `import toppra` raise ModuleNotFoundError, as on a machine without it
    for name in [m for m in sys.modules if m == "toppra" or m.startswith("toppra.")]:
        monkeypatch.delitem(sys.modules, name)
    monkeypatch.setitem(sys.modules, "toppra", None)


def test_tuning_says_how_to_install_toppra(without_toppra: None) -> None:
    with pytest.raises(ConfigError, match=r"pip install 'throwopt\[tuning\]'"):
        tuning.require_toppra()
    with pytest.raises(ConfigError, match="TOPP-RA is not installed"):
        tuning.throw_path()


def test_the_planner_benchmark_skips_only_the_comparison(without_toppra: None) -> None:
    result = _toppra_comparison(planner=None, requests=[], plans=[], count=3)
    assert result == {
        "skipped": "TOPP-RA is not installed: install the tuning extra "
        "(pip install 'throwopt[tuning]')"
    }


def test_with_toppra_installed_the_module_is_returned() -> None:
    import toppra

    assert tuning.require_toppra() is toppra
