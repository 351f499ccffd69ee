"""notebooks/*.ipynb run headless with the venv's kernel; outputs must be stripped."""

from __future__ import annotations

import sys
from pathlib import Path

import nbformat
import pytest

ROOT = Path(__file__).resolve().parents[1]
NOTEBOOK = ROOT / "notebooks" / "torque_limits.ipynb"

pytestmark = [pytest.mark.timeout(120), pytest.mark.slow]  # a Jupyter kernel process


def test_torque_limits_notebook_is_stripped() -> None:
    nb = nbformat.read(NOTEBOOK, as_version=4)
    for index, cell in enumerate(nb.cells):
        if cell.cell_type == "code":
            assert not cell.outputs, f"cell {index} has outputs: strip them"
            assert cell.execution_count is None, f"cell {index} has an execution count"


def test_torque_limits_notebook_runs_and_asserts() -> None:
    from jupyter_client.kernelspec import KernelSpecManager
    from nbclient import NotebookClient

    nb = nbformat.read(NOTEBOOK, as_version=4)
    # the venv's own interpreter as the kernel, whatever kernels the machine has installed
    manager = KernelSpecManager()
    manager.get_kernel_spec = lambda name: _venv_spec()  # type: ignore[method-assign]
    client = NotebookClient(
        nb,
        timeout=90,
        kernel_name="python3",
        kernel_spec_manager=manager,
        resources={"metadata": {"path": str(ROOT)}},
    )
    client.execute()
    last = nb.cells[-1]
    text = "".join(o.get("text", "") for o in last.outputs)
    assert "nominal" in text and "m/s" in text, text


def _venv_spec():
    from jupyter_client.kernelspec import KernelSpec

    return KernelSpec(
        argv=[sys.executable, "-m", "ipykernel_launcher", "-f", "{connection_file}"],
        display_name="venv",
        language="python",
    )
