# SPDX-License-Identifier: Apache-2.0
"""
Regenerate the "## Parameters" section of docs/interfaces.md from the nodes' parameter tables.

    python docs/generate_parameter_tables.py          # rewrite the section in place
    python docs/generate_parameter_tables.py --check  # exit 1 if the section is out of date

Only that section changes; ccc_bringup/test/test_parameter_tables.py checks it is up to date.
"""
from __future__ import annotations

import argparse
import importlib
from pathlib import Path
import sys

ROOT = Path(__file__).resolve().parents[1]
INTERFACES = ROOT / "docs" / "interfaces.md"
SRC = ROOT / "ccc_ws" / "src"
HEADING = "## Parameters\n"

#: (node name, module holding its TABLE), in the order of the document.
NODE_TABLES = (
    ("ccc_controller", "ccc_controller.parameters"),
    ("ccc_controller: learning", "ccc_controller.learning_setup"),
    ("trajectory_publisher", "ccc_paths.parameters"),
    ("stage_driver", "ccc_stage_driver.parameters"),
    ("bag_recorder", "ccc_tools.bag_recorder"),
)

INTRO = """\
Every parameter is declared once, in its node's table (`ccc_common.parameter_table.ParameterSpec`:
default and type, unit, range or choices, read-only), and declared from it with a descriptor
(description with unit, range, read-only where structural): `ros2 param describe /<node> <name>`
shows it. Changes are validated as a whole request (x and y set atomically are checked together);
an invalid request is rejected with a reason and changes nothing; accepted values apply at the next
sample (the trajectory publisher's path parameters at its next start). Read-only parameters are
structural: set them at start-up (`--ros-args -p` or `--params-file`).

Shipped files: `ccc_paths/config/trajectory_publisher.yaml`,
`ccc_controller/config/controller.yaml`, `ccc_stage_driver/config/stage_driver.yaml`; they list the
tables' defaults, which are the shipped, tuned values (a test checks every file against its table).
The bag recorder is described in docs/recording.md.

The tables below are generated from the node tables: after changing one, run
`python docs/generate_parameter_tables.py`.
"""


def _tables() -> list[tuple[str, object]]:
    """(node, TABLE) of every node; the workspace sources come first on sys.path, as in pytest."""
    for package in sorted(SRC.glob("ccc_*"), reverse=True):
        if str(package) not in sys.path:
            sys.path.insert(0, str(package))
    return [(node, importlib.import_module(module).TABLE) for node, module in NODE_TABLES]


def parameters_section() -> str:
    """Generate the whole "## Parameters" section, heading included, ending in one newline."""
    tables = _tables()
    from ccc_common.parameter_table import markdown_table

    parts = [HEADING, "\n", INTRO]
    for node, table in tables:
        rows = markdown_table(table)  # type: ignore[arg-type]
        parts += ["\n", f"### {node}\n", "\n", rows + "\n"]
    return "".join(parts)


def split_document(text: str) -> tuple[str, str, str]:
    """(before, the "## Parameters" section, after) of docs/interfaces.md."""
    start = text.index(HEADING)
    end = text.find("\n## ", start + len(HEADING))
    end = len(text) if end < 0 else end + 1
    return text[:start], text[start:end], text[end:]


def updated_document(text: str) -> str:
    before, _, after = split_document(text)
    section = parameters_section()
    return before + section + ("\n" + after if after else "")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--check", action="store_true",
                        help="only report whether it is up to date")
    args = parser.parse_args(argv)
    text = INTERFACES.read_text(encoding="utf-8")
    new = updated_document(text)
    if args.check:
        if new != text:
            print(f"{INTERFACES}: the Parameters section is out of date; "
                  f"run {Path(__file__).name}",
                  file=sys.stderr)
            return 1
        return 0
    if new != text:
        INTERFACES.write_text(new, encoding="utf-8")
        print(f"updated {INTERFACES}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
