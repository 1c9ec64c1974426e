# SPDX-License-Identifier: Apache-2.0
"""The NI card's parameter file in README.md and docs/hardware.md is one the driver takes."""

from __future__ import annotations

from pathlib import Path
import re

import pytest
import yaml

from ccc_common.parameter_table import defaults, file_problems
from ccc_stage_driver import parameters
from ccc_stage_driver.nidaqmx_backend import (
    NidaqmxSettings,
    settings_from_parameters,
    validate_nidaqmx_settings,
)

ROOT = Path(__file__).resolve().parents[4]


def card_file(document: str, heading: str) -> dict:
    """The ``stage_driver`` parameters of the first ```yaml block under ``heading``."""
    text = (ROOT / document).read_text(encoding="utf-8")
    section = text[text.index(heading):]
    block = re.search(r"```yaml\n(.*?)```", section, re.S)
    assert block, f"no ```yaml block under {heading!r} in {document}"
    loaded = yaml.safe_load(block.group(1))
    assert list(loaded) == [parameters.NODE_NAME]
    return loaded[parameters.NODE_NAME]["ros__parameters"]


@pytest.mark.parametrize(
    "document, heading",
    [
        ("README.md", "## On a real stage"),
        ("docs/hardware.md", "### Example parameter file"),
    ],
)
def test_the_card_file_is_valid_for_the_driver_and_describes_the_papers_rig(document, heading):
    values = card_file(document, heading)
    assert file_problems(parameters.TABLE, values, parameters.NODE_NAME) == []
    assert values["backend"] == "nidaqmx"
    settings = settings_from_parameters(values)
    assert validate_nidaqmx_settings(settings) is None
    # the paper's rig: 0.2 V/um sensors, gain 100 amplifiers, the card's +/-10 V AO range
    assert settings.sensor_v_per_m == (2.0e5, 2.0e5) and settings.amplifier_gain == (100.0, 100.0)
    assert settings.ai_channels == ("ai0", "ai1") and settings.ao_channels == ("ao0", "ao1")
    assert settings == NidaqmxSettings()  # the defaults are the rig's; only the backend differs
    shipped = defaults(parameters.TABLE)
    differ = {
        name for name, value in values.items()
        if (list(shipped[name]) if isinstance(shipped[name], tuple) else shipped[name]) != value
    }
    assert differ == {"backend"}


def test_readme_and_hardware_doc_give_the_same_file():
    assert card_file("README.md", "## On a real stage") == card_file(
        "docs/hardware.md", "### Example parameter file"
    )
