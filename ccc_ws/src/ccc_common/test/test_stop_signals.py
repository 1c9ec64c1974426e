# SPDX-License-Identifier: Apache-2.0
"""Ctrl-C as a lock-free flag: a second signal inside the first handler cannot deadlock."""

from __future__ import annotations

import os
import signal
import subprocess
import sys

import pytest

from ccc_common.stop_signals import StopSignals


@pytest.fixture
def restored_handlers():
    saved = {sig: signal.getsignal(sig) for sig in (signal.SIGINT, signal.SIGTERM)}
    yield
    for sig, handler in saved.items():
        signal.signal(sig, handler)


def test_a_signal_that_lands_inside_the_handler_is_recorded_and_returns(restored_handlers):
    stop = StopSignals()

    class SignalOnFirstAppend(list):
        raised = False

        def append(self, value):
            if not self.raised:
                self.raised = True
                signal.raise_signal(signal.SIGTERM)  # the second signal, mid-handler
            super().append(value)

    stop.received = SignalOnFirstAppend()
    assert not stop
    signal.raise_signal(signal.SIGINT)
    assert stop.received == [signal.SIGTERM, signal.SIGINT]  # the nested one finished first
    assert stop.wait(poll_s=0.01) == signal.SIGTERM


FAKE_SERVER = [sys.executable, "-m", "ccc_stage_driver.daqmx_fake_server", "--port", "0"]


@pytest.mark.parametrize("pause_s", [0.0, 0.2])
def test_the_fake_card_stops_cleanly_on_two_signals_back_to_back(pause_s):
    """As ``timeout -s INT`` sends them (the process, then its group): exit 0, no traceback."""
    for _ in range(5):
        server = subprocess.Popen(
            FAKE_SERVER, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
        )
        assert ":" in server.stdout.readline()
        if pause_s:
            subprocess.run(["sleep", str(pause_s)], check=True)
        os.kill(server.pid, signal.SIGINT)
        os.kill(server.pid, signal.SIGINT)
        try:
            out, err = server.communicate(timeout=20)
        except subprocess.TimeoutExpired:
            server.kill()
            raise AssertionError("the fake server did not stop on two SIGINTs") from None
        assert server.returncode == 0 and "Traceback" not in err, err
        assert '"open_tasks": []' in out
