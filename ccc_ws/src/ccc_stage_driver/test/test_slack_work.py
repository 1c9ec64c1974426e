# SPDX-License-Identifier: Apache-2.0
"""The driver's housekeeping in the loop's slack: when each piece of work runs."""

from __future__ import annotations

from ccc_stage_driver.slack_work import SlackWork


class Counter:
    """A piece of work that counts its runs."""

    def __init__(self) -> None:
        self.runs = 0

    def __call__(self) -> None:
        self.runs += 1


def test_while_ticking_work_waits_for_the_answer_and_runs_once():
    slack, report, graph = SlackWork(), Counter(), Counter()
    slack.offer(report, k=10, ticking=True)
    slack.offer(graph, k=10, ticking=True)
    assert (report.runs, graph.runs) == (0, 0) and slack
    slack.at_tick(11)  # the tick right after: the answer to sample 11 is still to come
    assert (report.runs, graph.runs) == (0, 0)
    slack.after_answer()
    assert (report.runs, graph.runs) == (1, 1) and not slack
    slack.after_answer()
    slack.at_tick(20)
    assert (report.runs, graph.runs) == (1, 1)


def test_without_an_answer_work_runs_at_the_tick_after_next():
    slack, report = SlackWork(), Counter()
    slack.offer(report, k=10, ticking=True)
    slack.at_tick(11)
    assert report.runs == 0
    slack.at_tick(12)
    assert report.runs == 1 and not slack


def test_work_still_waiting_when_its_timer_fires_again_runs_at_once():
    slack, report = SlackWork(), Counter()
    slack.offer(report, k=10, ticking=True)
    slack.offer(report, k=10, ticking=True)  # a second later, no tick and no answer since
    assert report.runs == 1 and not slack


def test_not_ticking_runs_at_once_and_work_done_otherwise_waits_no_more():
    slack, report = SlackWork(), Counter()
    slack.offer(report, k=0, ticking=False)
    assert report.runs == 1 and not slack
    slack.offer(report, k=5, ticking=True)
    slack.done(report)  # reported on a state change meanwhile
    slack.after_answer()
    assert report.runs == 1


def test_bound_methods_of_one_object_are_one_piece_of_work():
    class Node:
        """A driver's report as a bound method."""

        def __init__(self) -> None:
            self.reports = 0

        def report(self) -> None:
            self.reports += 1

    node, slack = Node(), SlackWork()
    slack.offer(node.report, k=1, ticking=True)
    slack.offer(node.report, k=1, ticking=True)
    assert node.reports == 1 and not slack
