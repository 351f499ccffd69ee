"""The programs' entry-point scripts in ``services/``: each is its ``throwopt`` sub-command.

The programs live in :mod:`throwopt.services`, inside the installed package; ``services/`` is
no package (nothing named ``services`` is installed to clash with another on a user's machine),
only three scripts that a deployment can run from a checkout.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

pytestmark = pytest.mark.timeout(120)


@pytest.mark.parametrize(
    ("script", "usage"),
    [
        ("planner.py", "usage: throwopt serve planner"),
        ("teleop.py", "usage: throwopt teleop"),
        ("bridge.py", "usage: throwopt bridge"),
    ],
)
@pytest.mark.slow
def test_a_script_is_its_sub_command(script: str, usage: str, tmp_path: Path) -> None:
    """``python services/<script> --help``, run from another directory, is the sub-command's
    help: the script finds the installed package, not a sibling module."""
    done = subprocess.run(
        [sys.executable, str(ROOT / "services" / script), "--help"],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        timeout=100,
        check=False,
    )
    assert done.returncode == 0, done.stderr
    assert done.stdout.startswith(usage), done.stdout[:200]
    assert "--connect ENDPOINT" in done.stdout and "--config ZENOH.json5" in done.stdout


def test_services_is_no_package() -> None:
    assert not (ROOT / "services" / "__init__.py").exists()
    assert sorted(p.name for p in (ROOT / "services").iterdir() if p.suffix == ".py") == [
        "bridge.py",
        "planner.py",
        "teleop.py",
    ]
