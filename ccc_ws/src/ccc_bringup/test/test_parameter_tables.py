# SPDX-License-Identifier: Apache-2.0
"""
One source of truth: the shipped parameter files and docs/interfaces.md against the node tables.

Every shipped ``config/*.yaml`` names only parameters of its node's table, with the right types and
in range, lists every parameter of the table and holds exactly its defaults (the defaults are the
shipped, tuned values); docs/interfaces.md's "## Parameters" tables are ``markdown_table(TABLE)``.
"""

from __future__ import annotations

import importlib
import importlib.util
from pathlib import Path
from types import ModuleType

import pytest
import yaml

from ccc_common.parameter_table import defaults, file_problems, markdown_table, names

SRC = Path(__file__).resolve().parents[2]
ROOT = SRC.parents[1]
GENERATOR = ROOT / "docs" / "generate_parameter_tables.py"

#: shipped file -> the module with its node's NODE_NAME and TABLE
SHIPPED = {
    "ccc_paths/config/trajectory_publisher.yaml": "ccc_paths.parameters",
    "ccc_controller/config/controller.yaml": "ccc_controller.parameters",
    "ccc_stage_driver/config/stage_driver.yaml": "ccc_stage_driver.parameters",
}


def _section(relative: str, module: ModuleType) -> dict:
    document = yaml.safe_load((SRC / relative).read_text(encoding="utf-8"))
    assert list(document) == [module.NODE_NAME], f"{relative}: one section, {module.NODE_NAME}"
    return document[module.NODE_NAME]["ros__parameters"]


#: shipped files that are not a node's defaults (a design, an example): their names and values
#: must still be valid for the node
VARIANTS = {
    "ccc_commission/config/designed_controller.yaml": "ccc_controller.parameters",
}


def test_every_shipped_parameter_file_is_checked() -> None:
    shipped = {str(p.relative_to(SRC)) for p in SRC.glob("ccc_*/config/*.yaml")}
    # stage.yaml: no node's file
    assert shipped - {"ccc_sim/config/stage.yaml"} == set(SHIPPED) | set(VARIANTS)


@pytest.mark.parametrize("relative", sorted(VARIANTS))
def test_shipped_variant_files_are_valid_for_their_node(relative: str) -> None:
    module = importlib.import_module(VARIANTS[relative])
    assert file_problems(module.TABLE, _section(relative, module), module.NODE_NAME) == []


@pytest.mark.parametrize("relative", sorted(SHIPPED))
def test_shipped_file_matches_its_table(relative: str) -> None:
    module = importlib.import_module(SHIPPED[relative])
    values = _section(relative, module)
    assert file_problems(module.TABLE, values, module.NODE_NAME) == []
    missing = [name for name in names(module.TABLE) if name not in values]
    assert not missing, f"{relative} lacks {missing}: list every parameter of the table"
    # a string array's default is a tuple in the table and a list in YAML
    expected = {
        name: list(value) if isinstance(value, tuple) else value
        for name, value in defaults(module.TABLE).items()
    }
    differ = {
        name: (value, expected[name])
        for name, value in values.items()
        if value != expected[name] or type(value) is not type(expected[name])
    }
    assert not differ, (
        f"{relative}: (file, table default) differ {differ}; the defaults are the "
        "shipped values: change both"
    )


def _generator() -> ModuleType:
    spec = importlib.util.spec_from_file_location("generate_parameter_tables", GENERATOR)
    assert spec and spec.loader
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_interfaces_md_parameter_tables_are_generated_from_the_tables() -> None:
    pytest.importorskip("rclpy")  # bag_recorder's table lives in the recorder node's module
    pytest.importorskip("rosbags")
    generator = _generator()
    text = generator.INTERFACES.read_text(encoding="utf-8")
    _, section, _ = generator.split_document(text)
    for node, module in generator.NODE_TABLES:
        table = markdown_table(importlib.import_module(module).TABLE)
        assert f"### {node}\n\n{table}\n" in section, (
            f"docs/interfaces.md: the {node} table is out of date; "
            f"run `python docs/generate_parameter_tables.py`"
        )
    assert section == generator.parameters_section(), (
        "docs/interfaces.md: the Parameters section is out of date; "
        "run `python docs/generate_parameter_tables.py`"
    )
    assert generator.updated_document(text) == text


def test_the_generator_replaces_only_the_parameters_section() -> None:
    generator = _generator()
    text = "# T\n\n## Topics\n\nkeep\n\n## Parameters\n\nold\n\n## Later\n\nkeep too\n"
    before, section, after = generator.split_document(text)
    assert (before, section, after) == (
        "# T\n\n## Topics\n\nkeep\n\n",
        "## Parameters\n\nold\n\n",
        "## Later\n\nkeep too\n",
    )
