# SPDX-License-Identifier: Apache-2.0
"""
One table per node of its ROS parameters: the single source of declarations, file checks and docs.

In the spirit of generate_parameter_library's YAML (not available as a wheel here): each
:class:`ParameterSpec` names one parameter with its default (which fixes its type), unit, range,
choices, description and whether it is read-only. The node declares from it
(:func:`ccc_common.ros_parameters.declare_table`), the ROS-free tools read parameter files through
it (:func:`with_defaults`), tests check every shipped ``config/*.yaml`` against it
(:func:`file_problems`) and ``docs/interfaces.md``'s tables are generated from it
(:func:`markdown_table`).

ROS-free.
"""

from __future__ import annotations

import array
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
import math
from typing import Any, Optional, Union

ParameterValue = Union[
    bool, int, float, str, tuple[str, ...], tuple[float, ...], tuple[int, ...]
]

#: Parameters every rclpy node has, accepted in a parameter file beside a node's own.
BUILTIN_PARAMETERS = ("use_sim_time",)


@dataclass(frozen=True)
class ParameterSpec:
    """
    One ROS parameter.

    ``default`` fixes the type (bool, int, float, str, a non-empty tuple of str: a string array,
    or a non-empty tuple of float: a double array). ``integers``: an integer array, whose
    default may be empty (``low``/``high`` bound each element). rclpy types an empty list as a
    byte array, so such a parameter is declared with dynamic typing (read-only ones only) and its
    type is checked here; a parameter file's ``[]`` reaches rclpy as "not set": also empty.
    """

    name: str
    default: ParameterValue
    description: str
    unit: str = ""
    low: Optional[float] = None
    high: Optional[float] = None
    read_only: bool = False
    choices: tuple[str, ...] = ()
    integers: bool = False

    def __post_init__(self) -> None:
        if (self.low is None) != (self.high is None):
            raise ValueError(f"{self.name}: give both ends of the range or neither")
        if self.integers and not (
            isinstance(self.default, tuple) and _all_integers(self.default) and self.read_only
        ):
            raise ValueError(f"{self.name}: an integer array needs a tuple of int, read-only")
        numeric = self.integers or (
            isinstance(self.default, (int, float)) and not isinstance(self.default, bool)
        )
        if self.low is not None and not numeric:
            raise ValueError(f"{self.name}: a range needs a numeric default")
        if self.choices and self.default not in self.choices:
            raise ValueError(f"{self.name}: default {self.default!r} is not one of {self.choices}")

    @property
    def type_name(self) -> str:
        if self.integers:
            return "integer array"
        if _is_double_array(self.default):
            return "double array"
        return "string array" if isinstance(self.default, tuple) else type(self.default).__name__

    @property
    def ros_default(self) -> Any:
        """The default as rclpy declares it (a list for a string or double array)."""
        return list(self.default) if isinstance(self.default, tuple) else self.default

    @property
    def full_description(self) -> str:
        """The descriptor text ``ros2 param describe`` shows: what it is, with its unit."""
        return f"{self.description} ({self.unit})" if self.unit else self.description

    def problem(self, value: Any) -> Optional[str]:
        """Why ``value`` cannot be this parameter (type, range, choices, finiteness), else None."""
        if self.integers:
            return self._integers_problem(value)
        if not same_type(self.default, value):
            return f"{self.name}={value!r}: must be a {self.type_name}"
        if isinstance(value, float) and not math.isfinite(value):
            return f"{self.name}={value!r}: must be finite"
        if _is_double_array(self.default) and not all(math.isfinite(item) for item in value):
            return f"{self.name}={list(value)!r}: every element must be finite"
        if self.low is not None and self.high is not None and not self.low <= value <= self.high:
            low, high = _number(self.low, self.default), _number(self.high, self.default)
            return f"{self.name}={value!r}: outside [{low}, {high}] {self.unit}".rstrip()
        if self.choices and value not in self.choices:
            return f"{self.name}={value!r}: use one of {', '.join(self.choices)}"
        return None

    def _integers_problem(self, value: Any) -> Optional[str]:
        if value is None:  # a parameter file's [] as rclpy reads it
            return None
        if not isinstance(value, (list, tuple, array.array)) or not _all_integers(value):
            return f"{self.name}={value!r}: must be a list of integers, e.g. [1] or []"
        if self.low is not None and self.high is not None:
            outside = [item for item in value if not self.low <= item <= self.high]
            if outside:
                return (
                    f"{self.name}={list(value)!r}: {outside} outside [{int(self.low)}, "
                    f"{int(self.high)}]"
                )
        return None


def same_type(default: ParameterValue, value: Any) -> bool:
    """
    ROS parameter typing.

    Bool is not an integer; an integer is accepted where a double is expected only as a file value
    (YAML writes 1 for 1.0), which rclpy converts on load.
    """
    if isinstance(default, bool) or isinstance(value, bool):
        return isinstance(default, bool) and isinstance(value, bool)
    if isinstance(default, float):
        return isinstance(value, (int, float))
    if _is_double_array(default):
        # rclpy hands a double array over as array.array('d'); a file gives a list
        return isinstance(value, (list, tuple, array.array)) and all(
            isinstance(item, (int, float)) and not isinstance(item, bool) for item in value
        )
    if isinstance(default, tuple):
        return isinstance(value, (list, tuple)) and all(isinstance(item, str) for item in value)
    return isinstance(value, type(default))


def _all_integers(values: Iterable[Any]) -> bool:
    return all(isinstance(item, int) and not isinstance(item, bool) for item in values)


def _is_double_array(default: ParameterValue) -> bool:
    return (
        isinstance(default, tuple)
        and len(default) > 0
        and all(isinstance(item, float) for item in default)
    )


ParameterTable = Sequence[ParameterSpec]


def names(table: ParameterTable) -> list[str]:
    return [spec.name for spec in table]


def defaults(table: ParameterTable) -> dict[str, ParameterValue]:
    return {spec.name: spec.default for spec in table}


def by_name(table: ParameterTable) -> dict[str, ParameterSpec]:
    return {spec.name: spec for spec in table}


def writable(table: ParameterTable) -> list[str]:
    """The names ``ros2 param set`` may change at run time."""
    return [spec.name for spec in table if not spec.read_only]


def file_problems(table: ParameterTable, values: Mapping[str, Any], node: str) -> list[str]:
    """
    Everything wrong with one node's section of a parameter file.

    Unknown names, wrong types, out of range.
    """
    specs = by_name(table)
    problems = [
        f"{node}: unknown parameter '{name}' (known: {', '.join(specs)})"
        for name in values
        if name not in specs and name not in BUILTIN_PARAMETERS
    ]
    problems += [
        f"{node}: {problem}"
        for name, value in values.items()
        if name in specs
        for problem in [specs[name].problem(value)]
        if problem
    ]
    return problems


def with_defaults(table: ParameterTable, values: Mapping[str, Any], node: str) -> dict[str, Any]:
    """
    A parameter-file section completed with the table's defaults.

    Any problem is a ValueError.
    """
    problems = file_problems(table, values, node)
    if problems:
        raise ValueError("; ".join(problems))
    merged = defaults(table)
    merged.update({name: value for name, value in values.items() if name in merged})
    for spec in (
        table
    ):  # as rclpy does on load: a YAML integer where a double is declared becomes a double
        if spec.integers:
            merged[spec.name] = tuple(merged[spec.name] or ())
        elif isinstance(spec.default, float):
            merged[spec.name] = float(merged[spec.name])
        elif _is_double_array(spec.default):
            merged[spec.name] = tuple(float(item) for item in merged[spec.name])
    return merged


def markdown_table(table: ParameterTable) -> str:
    """
    The node's parameter table as docs/interfaces.md shows it (generated.

    Checked by a test).
    """
    rows = [
        "| name | type | default | unit | range / choices | read-only | description |",
        "| --- | --- | --- | --- | --- | --- | --- |",
    ]
    for spec in table:
        if spec.choices:
            allowed = ", ".join(spec.choices)
        elif spec.low is not None:
            allowed = f"{_number(spec.low, spec.default)} .. {_number(spec.high, spec.default)}"
        else:
            allowed = ""
        default = _markdown_value(spec.default)
        rows.append(
            f"| `{spec.name}` | {spec.type_name} | {default} | {spec.unit} | {allowed} | "
            f"{'yes' if spec.read_only else ''} | {spec.description} |"
        )
    return "\n".join(rows)


def _markdown_value(value: ParameterValue) -> str:
    if isinstance(value, bool):
        return "`true`" if value else "`false`"
    if isinstance(value, str):
        return f'`"{value}"`' if value == "" else f"`{value}`"
    if _is_double_array(value):
        return "`[" + ", ".join(f"{item:g}" for item in value) + "]`"  # type: ignore[str-format]
    if isinstance(value, tuple) and _all_integers(value):
        return "`[" + ", ".join(str(item) for item in value) + "]`"
    if isinstance(value, tuple):
        return "`[" + ", ".join(value) + "]`"  # type: ignore[arg-type]
    return f"`{value:g}`" if isinstance(value, float) else f"`{value}`"


def per_axis(
    stem: str, default: ParameterValue, description: str, **kwargs: Any
) -> Iterable[ParameterSpec]:
    """``<stem>_x`` and ``<stem>_y`` with the same default, unit and range."""
    for axis in "xy":
        yield ParameterSpec(f"{stem}_{axis}", default, f"{description}, {axis}", **kwargs)


def _number(value: float, default: ParameterValue) -> str:
    """A range end as the parameter's type shows it: integers in full, doubles in %g."""
    return str(int(value)) if isinstance(default, int) else f"{value:g}"
