# SPDX-License-Identifier: Apache-2.0
"""
Stage-model YAML in ccc_sim's format: what ``ccc_sim.model.StageParams.from_yaml`` loads.

A flat mapping of every ``StageParams`` field; floats written so YAML 1.1 reads them back as
numbers (``1.0e-06``, never ``1e-06``, which PyYAML reads as a string), ints for the bit and
operator counts. The file is checked by loading it back before it is left in place.
"""

from __future__ import annotations

from collections.abc import Mapping
import os
import pathlib
from typing import Any

from ccc_sim.model import StageParams


def _number(value: int | float) -> str:
    if isinstance(value, int) and not isinstance(value, bool):
        return str(value)
    text = repr(float(value))
    if "e" in text or "E" in text:
        mantissa, exponent = text.lower().split("e")
        if "." not in mantissa:
            mantissa += ".0"
        sign = "-" if exponent.startswith("-") else "+"
        text = f"{mantissa}e{sign}{int(exponent.lstrip('+-')):02d}"
    return text


def write_stage_yaml(
    params: StageParams | Mapping[str, Any],
    path: str | os.PathLike[str],
    header: str = "",
    comments: Mapping[str, str] | None = None,
) -> StageParams:
    """
    Write ``params`` (a ``StageParams`` or a mapping ``StageParams.from_dict`` takes) to ``path``.

    ``header``: comment lines at the top (the source of the numbers); ``comments``: an end-of-line
    comment per field. Returns the parameters read back from the written file (equal to the input).
    A mapping that is not a valid stage raises ``ValueError`` before anything is written.
    """
    stage = params if isinstance(params, StageParams) else StageParams.from_dict(params)
    lines = [f"# {line}".rstrip() for line in header.splitlines()] if header else []
    for name, value in stage.to_dict().items():
        note = (comments or {}).get(name)
        lines.append(f"{name}: {_number(value)}" + (f"  # {note}" if note else ""))
    target = pathlib.Path(path)
    target.parent.mkdir(parents=True, exist_ok=True)
    partial = target.with_name(target.name + ".partial")
    partial.write_text("\n".join(lines) + "\n", encoding="utf-8")
    try:
        loaded = StageParams.from_yaml(partial)
    except ValueError:
        partial.unlink()
        raise
    if loaded != stage:
        partial.unlink()
        raise ValueError(f"{target}: the written stage model does not read back equal")
    os.replace(partial, target)
    return loaded
