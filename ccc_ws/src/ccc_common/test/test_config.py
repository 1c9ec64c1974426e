# SPDX-License-Identifier: Apache-2.0
"""
The one config locator.

Beside the imported package, then the ament prefixes, then sys.prefix.
"""

from __future__ import annotations

from pathlib import Path
import sys

import pytest

from ccc_common.config import config_candidates, config_file, node_parameters


def _fake_package(root: Path, name: str, with_config: bool) -> None:
    package = root / name / name
    package.mkdir(parents=True)
    (package / "__init__.py").write_text("")
    if with_config:
        (root / name / "config").mkdir()
        (root / name / "config" / "node.yaml").write_text(
            "node:\n  ros__parameters:\n    source: true\n"
        )


def test_the_package_source_comes_first_then_prefixes_in_order_then_sys_prefix(
    monkeypatch: pytest.MonkeyPatch, tmp_path: Path
) -> None:
    _fake_package(tmp_path / "src", "fake_pkg", with_config=True)
    monkeypatch.syspath_prepend(str(tmp_path / "src" / "fake_pkg"))
    for prefix in ("first", "second"):
        installed = tmp_path / prefix / "share" / "fake_pkg" / "config" / "node.yaml"
        installed.parent.mkdir(parents=True)
        installed.write_text(f"node:\n  ros__parameters:\n    prefix: {prefix}\n")
    monkeypatch.setenv("AMENT_PREFIX_PATH", f"{tmp_path / 'first'}:{tmp_path / 'second'}")
    monkeypatch.setattr(sys, "prefix", str(tmp_path / "sys_prefix"))
    candidates = config_candidates("fake_pkg", "node.yaml")
    assert candidates == [
        tmp_path / "src" / "fake_pkg" / "config" / "node.yaml",
        tmp_path / "first" / "share" / "fake_pkg" / "config" / "node.yaml",
        tmp_path / "second" / "share" / "fake_pkg" / "config" / "node.yaml",
        tmp_path / "sys_prefix" / "share" / "fake_pkg" / "config" / "node.yaml",
    ]
    assert node_parameters(config_file("fake_pkg", "node.yaml"), "node") == {"source": True}


def test_an_installed_package_without_source_config_finds_the_first_prefix(
    monkeypatch: pytest.MonkeyPatch, tmp_path: Path
) -> None:
    _fake_package(tmp_path / "site", "fake_installed", with_config=False)
    monkeypatch.syspath_prepend(str(tmp_path / "site" / "fake_installed"))
    installed = tmp_path / "install" / "share" / "fake_installed" / "config" / "node.yaml"
    installed.parent.mkdir(parents=True)
    installed.write_text("node:\n  ros__parameters:\n    prefix: install\n")
    monkeypatch.setenv("AMENT_PREFIX_PATH", f"{tmp_path / 'other'}:{tmp_path / 'install'}")
    assert config_file("fake_installed", "node.yaml") == installed
    monkeypatch.setenv("AMENT_PREFIX_PATH", "")
    monkeypatch.setattr(sys, "prefix", str(tmp_path / "empty"))
    with pytest.raises(
        FileNotFoundError, match="config/node.yaml of package fake_installed not found; looked in"
    ):
        config_file("fake_installed", "node.yaml")
