# SPDX-License-Identifier: Apache-2.0
"""ParameterSpec and the table helpers: types, ranges, choices, file checks, docs, axis pairs."""

from __future__ import annotations

import math

import pytest

from ccc_common.parameter_table import (
    BUILTIN_PARAMETERS,
    by_name,
    defaults,
    file_problems,
    markdown_table,
    names,
    ParameterSpec,
    per_axis,
    same_type,
    with_defaults,
    writable,
)

GAIN = ParameterSpec("gain", 2.5, "loop gain", unit="V/m", low=0.0, high=10.0)
TURNS = ParameterSpec("turns", 4, "number of circles", low=1, high=1000)
MODE = ParameterSpec(
    "mode", "realtime", "sampling mode", choices=("realtime", "lockstep"), read_only=True
)
ON = ParameterSpec("enabled", True, "switch")
TOPICS = ParameterSpec("topics", ("a", "/b"), "topics to record", read_only=True)
TABLE = (GAIN, TURNS, MODE, ON, TOPICS)


def test_the_default_fixes_the_type_name_and_the_ros_default() -> None:
    assert [spec.type_name for spec in TABLE] == ["float", "int", "str", "bool", "string array"]
    assert TOPICS.ros_default == ["a", "/b"] and GAIN.ros_default == 2.5
    assert GAIN.full_description == "loop gain (V/m)"
    assert TURNS.full_description == "number of circles"


@pytest.mark.parametrize(
    "kwargs, message",
    [
        ({"low": 0.0}, "both ends"),
        ({"default": "x", "low": 0.0, "high": 1.0}, "numeric default"),
        ({"default": True, "low": 0.0, "high": 1.0}, "numeric default"),
        ({"default": "x", "choices": ("a", "b")}, "not one of"),
    ],
)
def test_inconsistent_specs_are_refused(kwargs: dict, message: str) -> None:
    fields = {"name": "p", "default": 1.0, "description": "d"}
    fields.update(kwargs)
    with pytest.raises(ValueError, match=message):
        ParameterSpec(**fields)


def test_problem_checks_type_finiteness_range_and_choices() -> None:
    assert GAIN.problem(0.0) is None and GAIN.problem(10.0) is None and GAIN.problem(3) is None
    assert GAIN.problem(10.5) == "gain=10.5: outside [0, 10] V/m"
    assert GAIN.problem(-1e-9) == "gain=-1e-09: outside [0, 10] V/m"
    assert GAIN.problem(math.nan) == "gain=nan: must be finite"
    assert GAIN.problem(math.inf) == "gain=inf: must be finite"
    assert GAIN.problem("2.5") == "gain='2.5': must be a float"
    assert GAIN.problem(True) == "gain=True: must be a float"
    assert TURNS.problem(1000) is None
    assert TURNS.problem(0) == "turns=0: outside [1, 1000]"  # no unit: no trailing space
    assert TURNS.problem(4.0) == "turns=4.0: must be a int"
    assert MODE.problem("lockstep") is None
    assert MODE.problem("fast") == "mode='fast': use one of realtime, lockstep"
    assert ON.problem(1) == "enabled=1: must be a bool"
    assert TOPICS.problem(["x"]) is None and TOPICS.problem([]) is None
    assert TOPICS.problem(["x", 1]) == "topics=['x', 1]: must be a string array"


@pytest.mark.parametrize(
    "default, value, same",
    [
        (1.0, 2.0, True),
        (1.0, 2, True),
        (1.0, True, False),
        (1.0, "1", False),
        (1, 2, True),
        (1, 2.0, False),
        (1, True, False),
        (True, False, True),
        (True, 0, False),
        ("a", "b", True),
        ("a", 1, False),
        (("a",), ["b", "c"], True),
        (("a",), ("b",), True),
        (("a",), ["b", 2], False),
        (("a",), "b", False),
    ],
)
def test_same_type_follows_ros_typing(default: object, value: object, same: bool) -> None:
    assert same_type(default, value) is same  # type: ignore[arg-type]


def test_table_views() -> None:
    assert names(TABLE) == ["gain", "turns", "mode", "enabled", "topics"]
    assert defaults(TABLE) == {
        "gain": 2.5,
        "turns": 4,
        "mode": "realtime",
        "enabled": True,
        "topics": ("a", "/b"),
    }
    assert by_name(TABLE)["turns"] is TURNS
    assert writable(TABLE) == ["gain", "turns", "enabled"]


def test_file_problems_lists_every_problem_with_the_node() -> None:
    assert file_problems(TABLE, {}, "n") == []
    assert file_problems(TABLE, {"gain": 3, "use_sim_time": True}, "n") == []
    assert "use_sim_time" in BUILTIN_PARAMETERS
    problems = file_problems(TABLE, {"gian": 1.0, "gain": 11.0, "mode": "fast", "turns": 2}, "n")
    assert problems == [
        "n: unknown parameter 'gian' (known: gain, turns, mode, enabled, topics)",
        "n: gain=11.0: outside [0, 10] V/m",
        "n: mode='fast': use one of realtime, lockstep",
    ]


def test_with_defaults_completes_and_converts_like_rclpy() -> None:
    merged = with_defaults(TABLE, {"gain": 3, "turns": 7, "use_sim_time": True}, "n")
    assert merged == {
        "gain": 3.0,
        "turns": 7,
        "mode": "realtime",
        "enabled": True,
        "topics": ("a", "/b"),
    }
    assert type(merged["gain"]) is float and type(merged["turns"]) is int
    assert "use_sim_time" not in merged
    assert with_defaults(TABLE, {}, "n") == defaults(TABLE)
    match = r"n: unknown parameter 'x'.*; n: turns=0: outside \[1, 1000\]"
    with pytest.raises(ValueError, match=match):
        with_defaults(TABLE, {"x": 1, "turns": 0}, "n")


def test_markdown_table_rows() -> None:
    lines = markdown_table(TABLE).splitlines()
    assert lines[:2] == [
        "| name | type | default | unit | range / choices | read-only | description |",
        "| --- | --- | --- | --- | --- | --- | --- |",
    ]
    assert lines[2:] == [
        "| `gain` | float | `2.5` | V/m | 0 .. 10 |  | loop gain |",
        "| `turns` | int | `4` |  | 1 .. 1000 |  | number of circles |",
        "| `mode` | str | `realtime` |  | realtime, lockstep | yes | sampling mode |",
        "| `enabled` | bool | `true` |  |  |  | switch |",
        "| `topics` | string array | `[a, /b]` |  |  | yes | topics to record |",
    ]
    empty = ParameterSpec("file", "", "a path", read_only=True)
    small = ParameterSpec("rate", 2.5e-7, "a rate", unit="m", low=1e-9, high=5e-5)
    assert markdown_table([empty, small]).splitlines()[2:] == [
        '| `file` | str | `""` |  |  | yes | a path |',
        "| `rate` | float | `2.5e-07` | m | 1e-09 .. 5e-05 |  | a rate |",
    ]


def test_per_axis_gives_x_and_y_with_the_same_range() -> None:
    x, y = per_axis("u_max", 10.0, "highest input", unit="V", low=-2.0, high=10.0, read_only=True)
    assert (x.name, y.name) == ("u_max_x", "u_max_y")
    assert (x.description, y.description) == ("highest input, x", "highest input, y")
    for spec in (x, y):
        fields = (spec.default, spec.unit, spec.low, spec.high, spec.read_only)
        assert fields == (10.0, "V", -2.0, 10.0, True)
    assert x.problem(10.5) == "u_max_x=10.5: outside [-2, 10] V"
