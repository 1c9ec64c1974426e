# SPDX-License-Identifier: Apache-2.0
"""Publishers counted by endpoint GID; a dead commander's leftover endpoint is not a second one."""

from ccc_stage_driver.endpoints import (
    CommandActivity,
    CommanderWatch,
    Endpoint,
    LEFTOVER_QUIET_S,
    second_drivers,
)

DRIVER_A = Endpoint(b"\x01" * 16, "/stage_driver")
DRIVER_B = Endpoint(b"\x02" * 16, "/stage_driver")  # the same node name, another process
OLD = Endpoint(b"\x03" * 16, "/ccc_controller")
NEW = Endpoint(b"\x04" * 16, "_NODE_NAMESPACE_UNKNOWN_/_NODE_NAME_UNKNOWN_")
ROGUE = Endpoint(b"\x05" * 16, "/rogue")


def test_a_second_driver_with_the_same_node_name_is_caught_by_its_endpoint():
    assert second_drivers("/stage/position", [DRIVER_A]) is None
    fault = second_drivers("/stage/position", [DRIVER_A, DRIVER_B])
    assert fault.startswith("a second stage driver publishes /stage/position: 2 publishers")
    assert "/stage_driver, /stage_driver" in fault
    # the same endpoint listed twice is one publisher
    assert second_drivers("/stage/position", [DRIVER_A, DRIVER_A]) is None


def test_a_newcomer_while_commands_flow_is_a_second_commander():
    watch = CommanderWatch("/stage/command")
    assert watch.update([OLD], 0.0, 0) == (None, [])
    fault, notes = watch.update([OLD, ROGUE], 0.2, 0)
    assert fault == "2 publishers on /stage/command (/ccc_controller, /rogue): one commander only"
    assert not notes and not watch.leftovers


def test_a_silent_endpoint_beside_a_newcomer_is_a_leftover_until_it_leaves_the_graph():
    watch = CommanderWatch("/stage/command")
    watch.update([OLD], 0.0, 0)
    fault, notes = watch.update([OLD, NEW], LEFTOVER_QUIET_S + 1.0, 0)
    assert fault is None and list(watch.leftovers) == [OLD.gid]
    assert "taken for a dead process's leftover endpoint" in notes[0]
    assert watch.update([OLD, NEW], 0.0, 0) == (None, [])  # the new one commands: still fine
    # a third publisher while the new one commands is a second commander again
    fault, _ = watch.update([OLD, NEW, ROGUE], 0.0, 0)
    assert fault.startswith("2 publishers on /stage/command")
    fault, notes = watch.update([NEW], 0.0, 0)
    assert fault is None and "left the graph" in notes[0] and not watch.leftovers


def test_a_leftover_that_answers_samples_is_a_second_commander():
    watch = CommanderWatch("/stage/command")
    watch.update([OLD], 0.0, 3)
    watch.update([OLD, NEW], 5.0, 3)
    assert watch.update([OLD, NEW], 0.0, 3)[0] is None
    fault, _ = watch.update([OLD, NEW], 0.0, 4)
    assert "taken for a dead process's leftover endpoint, sends commands" in fault


def test_command_activity_finds_the_silence_before_a_newcomer():
    activity = CommandActivity()
    assert activity.quiet(0.0) == float("inf")
    count = 0
    for step in range(10):  # a commander answering every period, checked every 0.2 s
        count += 200
        activity.observe(step * 0.2, count)
    assert activity.quiet(1.8) <= 0.2 + 1e-9
    # it dies at 1.8 s; its successor's first commands arrive at 4.0 s, seen before the graph
    for now in (2.0, 2.2, 3.8):
        activity.observe(now, count)
    count += 50
    activity.observe(4.0, count)
    assert activity.quiet(4.2) >= 2.0
