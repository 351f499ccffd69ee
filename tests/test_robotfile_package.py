"""The arm a non-editable install runs: the default robot file and its URDF are package data,
and the checkout's ``robot/urdf/agile_arm.urdf`` is that one file, not a second copy."""

from __future__ import annotations

import fnmatch
import tomllib
from pathlib import Path

import throwopt
from throwopt.robot.config import DEFAULT_URDF, REPO_ROOT
from throwopt.robot.model import load_model
from throwopt.robot.robotfile import DEFAULT_ROBOT_FILE, default_robot_file

PACKAGE = Path(throwopt.__file__).resolve().parent


def _package_data() -> list[str]:
    pyproject = tomllib.loads((REPO_ROOT / "pyproject.toml").read_text())
    return pyproject["tool"]["setuptools"]["package-data"]["throwopt"]


def _shipped(path: Path) -> bool:
    """Whether setuptools puts ``path`` (inside the package) into a wheel."""
    relative = path.resolve().relative_to(PACKAGE).as_posix()
    return any(fnmatch.fnmatchcase(relative, pattern) for pattern in _package_data())


def test_the_default_arm_is_package_data() -> None:
    assert DEFAULT_URDF.is_file() and not DEFAULT_URDF.is_symlink()
    assert _shipped(DEFAULT_URDF), (DEFAULT_URDF, _package_data())
    assert _shipped(DEFAULT_ROBOT_FILE)
    assert not _shipped(PACKAGE / "robot" / "model.py")  # the check can fail
    # the default robot file names the shipped URDF, by a path inside the package
    robot = default_robot_file()
    assert robot.urdf_path == DEFAULT_URDF.resolve()
    assert robot.urdf_path.is_relative_to(PACKAGE)
    assert load_model().urdf_path == DEFAULT_URDF.resolve()


def test_the_checkouts_urdf_is_the_packaged_file_itself() -> None:
    documented = REPO_ROOT / "robot" / "urdf" / "agile_arm.urdf"
    assert documented.resolve() == DEFAULT_URDF.resolve()
    assert documented.read_bytes() == DEFAULT_URDF.read_bytes()
