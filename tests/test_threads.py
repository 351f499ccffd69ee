"""The process's BLAS threads: the limit reaches the libraries numpy and SciPy loaded."""

from __future__ import annotations

import subprocess
import sys

import pytest

from throwopt.threads import limit_blas_threads

_PROBE = """
import json, sys
from threadpoolctl import threadpool_info
import numpy, scipy.linalg
before = [i["num_threads"] for i in threadpool_info() if i["user_api"] == "blas"]
{call}
after = [i["num_threads"] for i in threadpool_info() if i["user_api"] == "blas"]
print(json.dumps([before, after]))
"""


def _threads(call: str) -> tuple[list[int], list[int]]:
    import json

    out = subprocess.run(
        [sys.executable, "-c", _PROBE.format(call=call)],
        capture_output=True,
        text=True,
        check=True,
        env={"OPENBLAS_NUM_THREADS": "2", "PATH": ""},
        timeout=60,
    ).stdout
    before, after = json.loads(out)
    return before, after


def test_the_limit_sets_every_loaded_blas_to_one_thread() -> None:
    before, after = _threads("from throwopt.threads import limit_blas_threads as f; f(1)")
    assert before and all(n == 2 for n in before), before
    assert after == [1] * len(before)


def test_the_cli_limits_the_blas_of_its_programs() -> None:
    before, after = _threads(
        "import contextlib, io\nfrom throwopt.cli import main\n"
        "with contextlib.redirect_stdout(io.StringIO()):\n    assert main(['model']) == 0"
    )
    assert after == [1] * len(before)


@pytest.mark.parametrize("threads", [0, -1, 1.5, True])
def test_a_thread_count_below_one_or_not_an_int_is_refused(threads) -> None:
    with pytest.raises(ValueError, match="must be an int >= 1"):
        limit_blas_threads(threads)
