# SPDX-License-Identifier: Apache-2.0
"""
ament_pep257 over this package, as ros2/demos runs it.

The "ament" convention plus D401, as ccc_ws/src/flake8.ini states.
"""

from pathlib import Path

from ament_pep257.main import main
import pytest

PACKAGE_DIR = Path(__file__).resolve().parents[1]


@pytest.mark.linter
@pytest.mark.pep257
def test_pep257(monkeypatch):
    monkeypatch.chdir(PACKAGE_DIR)
    rc = main(argv=["--add-ignore", "D401", str(PACKAGE_DIR)])
    assert rc == 0, "Found code style errors / warnings"
