# SPDX-License-Identifier: Apache-2.0
"""
A watchdog that ends the process from a thread of its own, with no Python (and no GIL) involved.

For a teardown that can deadlock in C with the GIL held (Fast DDS deleting a participant, #19):
there no Python thread runs, not even a signal handler, so the watchdog is two POSIX timers
(``timer_create`` with ``SIGEV_THREAD``): at the limit glibc starts a thread that calls
``puts(message)``, and a moment later one that calls ``_exit(code)``. Linux with glibc; elsewhere
:func:`arm` returns None and the caller falls back to ``faulthandler`` (exit 1).
"""

from __future__ import annotations

import ctypes
from typing import Any, Optional

CLOCK_MONOTONIC = 1
SIGEV_THREAD = 2
_IONBF = 2
#: The message goes out this long before the exit.
MESSAGE_LEAD_S = 0.05


class _Sigevent(ctypes.Structure):
    """glibc's ``struct sigevent`` (64 bytes) with its ``_sigev_thread`` member."""

    _fields_ = [
        ("value", ctypes.c_void_p),  # union sigval: what the function is called with
        ("signo", ctypes.c_int),
        ("notify", ctypes.c_int),
        ("function", ctypes.c_void_p),
        ("attributes", ctypes.c_void_p),
        ("_pad", ctypes.c_byte * 32),
    ]


class _Timespec(ctypes.Structure):
    _fields_ = [("sec", ctypes.c_long), ("nsec", ctypes.c_long)]


class _Itimerspec(ctypes.Structure):
    _fields_ = [("interval", _Timespec), ("value", _Timespec)]


class Watchdog:
    """Armed timers; :meth:`disarm` deletes them (the process goes on)."""

    def __init__(self, libc: Any, timers: list[ctypes.c_void_p], message: Any) -> None:
        self._libc = libc
        self._timers = timers
        self._message = message  # the C string must outlive the timers

    def disarm(self) -> None:
        for timer in self._timers:
            self._libc.timer_delete(timer)
        self._timers = []


def _start_timer(libc: Any, seconds: float, function: Any, value: int) -> ctypes.c_void_p:
    event = _Sigevent(
        value=value, notify=SIGEV_THREAD, function=ctypes.cast(function, ctypes.c_void_p).value
    )
    timer = ctypes.c_void_p()
    if libc.timer_create(CLOCK_MONOTONIC, ctypes.byref(event), ctypes.byref(timer)) != 0:
        raise OSError(ctypes.get_errno(), "timer_create")
    whole = int(seconds)
    spec = _Itimerspec(value=_Timespec(whole, int((seconds - whole) * 1e9)))
    if libc.timer_settime(timer, 0, ctypes.byref(spec), None) != 0:
        libc.timer_delete(timer)
        raise OSError(ctypes.get_errno(), "timer_settime")
    return timer


def arm(limit_s: float, message: str, code: int = 0) -> Optional[Watchdog]:
    """
    After ``limit_s`` print ``message`` (a line on stdout) and ``_exit(code)``; None: unavailable.

    C's stdout is made unbuffered, so the line is out before the exit (Python's own
    ``sys.stdout`` does not go through it).
    """
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        stdout = ctypes.c_void_p.in_dll(libc, "stdout")
        puts, leave = libc.puts, libc._exit
        libc.timer_create, libc.timer_settime, libc.timer_delete  # glibc >= 2.34 (else librt)
    except (OSError, AttributeError, ValueError):
        return None
    libc.setvbuf(stdout, None, _IONBF, 0)
    text = ctypes.create_string_buffer(message.encode(errors="replace"))
    timers: list[ctypes.c_void_p] = []
    try:
        timers.append(_start_timer(libc, limit_s, puts, ctypes.addressof(text)))
        timers.append(_start_timer(libc, limit_s + MESSAGE_LEAD_S, leave, code))
    except OSError:
        Watchdog(libc, timers, text).disarm()
        return None
    return Watchdog(libc, timers, text)
