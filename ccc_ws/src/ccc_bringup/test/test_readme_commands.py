# SPDX-License-Identifier: Apache-2.0
"""
The README's pip-only commands run exactly as typed.

The ```bash block of the section "On a pip-only machine" is extracted from README.md; its first
line is the set-up, every other line one command. Each runs as ``bash -c "<set-up> && <command>"``
in a temporary folder that links the repository's ``.venv`` and ``ccc_ws`` (so the relative paths
of the README work and ``out/`` lands in the temporary folder), with a private ROS_DOMAIN_ID.
A command whose comment says "until Ctrl-C" gets a SIGINT after a few seconds, as a user would
send it; it must then exit 0 too.
"""
from __future__ import annotations

import json
import os
from pathlib import Path
import random
import re
import signal
import subprocess

import pytest

REPO = Path(__file__).resolve().parents[4]
README = REPO / "README.md"
SECTION = "## On a pip-only machine"
UNTIL_CTRL_C = "until Ctrl-C"
INTERRUPT_AFTER = 6.0  # s: the nodes are up and the recorder has subscribed
TIMEOUT = 60.0  # s per command


def readme_block() -> tuple[str, list[str]]:
    """(set-up line, commands) of the pip-only section's ```bash block."""
    text = README.read_text(encoding="utf-8")
    section = text[text.index(SECTION):]
    section = section[:section.find("\n## ", 1)] if "\n## " in section[1:] else section
    match = re.search(r"```bash\n(.*?)```", section, re.S)
    assert match, "no ```bash block in the README's pip-only section"
    lines = [line for line in match.group(1).splitlines() if line.strip()]
    return lines[0], lines[1:]


def command_of(line: str) -> str:
    """The command without its trailing comment (a '#' that follows two spaces)."""
    return re.split(r"\s{2,}#", line, maxsplit=1)[0].strip()


def workdir(tmp_path: Path) -> Path:
    for name in (".venv", "ccc_ws"):
        (tmp_path / name).symlink_to(REPO / name)
    return tmp_path


def run_line(setup: str, line: str, cwd: Path) -> tuple[int, str]:
    env = dict(os.environ)
    env["ROS_DOMAIN_ID"] = str(random.randint(150, 199))
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    env.pop("PYTHONPATH", None)  # the set-up line alone must be enough
    process = subprocess.Popen(["bash", "-c", f"{setup} && {line}"], cwd=cwd, env=env,
                               stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                               start_new_session=True)
    try:
        if UNTIL_CTRL_C in line:
            try:
                output, _ = process.communicate(timeout=INTERRUPT_AFTER)
            except subprocess.TimeoutExpired:
                os.killpg(process.pid, signal.SIGINT)
                output, _ = process.communicate(timeout=TIMEOUT)
            else:
                pytest.fail(f"{line!r} ended before Ctrl-C:\n{output}")
        else:
            output, _ = process.communicate(timeout=TIMEOUT)
    finally:
        if process.poll() is None:
            os.killpg(process.pid, signal.SIGKILL)
            process.wait()
    return process.returncode, output


def check_output(command: str, output: str, cwd: Path) -> None:
    """What the command says it produces."""
    record = re.search(r"--record (\S+)", command)
    if record:
        assert (cwd / record.group(1) / "metadata.yaml").is_file(), output
        assert "closed " + record.group(1) in output, output
    bag = re.search(r"output:=(\S+)", command)
    if bag:
        assert (cwd / bag.group(1) / "metadata.yaml").is_file(), output
    if "ccc_tools.report" in command:
        out = re.search(r"--out (\S+)", command).group(1)
        assert (cwd / out / "report.md").is_file(), output
        assert list((cwd / out).glob("*.png")), output
    if "--json" in command:
        results = json.loads(output[output.index("["):])
        assert {r["controller"] for r in results} == {"pi", "pi+ccc"}
    if "ccc_tools.tuning" in command:
        assert "kp_x" in output, output
    if command.endswith("ccc_bringup.launcher"):
        assert "[trajectory_publisher]" in output and "published path" in output, output


def test_block_shape():
    setup, commands = readme_block()
    assert setup == ("source .venv/bin/activate && export AMENT_PREFIX_PATH=$VIRTUAL_ENV"
                     " && source ccc_ws/install/setup.bash")
    assert commands
    for line in commands:
        # what the re-layer broke: console scripts colcon installs under install/<pkg>/lib/<pkg>/
        assert not re.match(r"(ccc_bringup|ccc_report|ccc_experiment|ccc_tuning|ccc_demo)\b",
                            command_of(line)), f"{line!r}: not on PATH after the set-up"


@pytest.mark.ros
def test_readme_commands_run_as_typed(tmp_path):
    setup, commands = readme_block()
    cwd = workdir(tmp_path)
    for line in commands:  # in order: the report reads the bag an earlier line records
        code, output = run_line(setup, line, cwd)
        assert code == 0, f"{line!r} exited {code}:\n{output[-4000:]}"
        check_output(command_of(line), output, cwd)
