# SPDX-License-Identifier: Apache-2.0
"""ament_flake8 over this package, as ros2/demos runs it (config: ../../flake8.ini)."""

from pathlib import Path

from ament_flake8.main import main_with_errors
import pytest

PACKAGE_DIR = Path(__file__).resolve().parents[1]
CONFIG = PACKAGE_DIR.parent / "flake8.ini"


@pytest.mark.flake8
@pytest.mark.linter
def test_flake8(monkeypatch):
    # ament_flake8 walks the working directory for AMENT_IGNORE markers: run it from the package
    # so the result (and the time taken) is the same from the repository root or `colcon test`.
    monkeypatch.chdir(PACKAGE_DIR)
    rc, errors = main_with_errors(argv=["--config", str(CONFIG), str(PACKAGE_DIR)])
    assert rc == 0, "Found %d code style errors / warnings:\n" % len(errors) + "\n".join(errors)
