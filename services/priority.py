"""Scheduling priorities of service processes: on a loaded machine the 100 Hz control loop and the 20 Hz
command sources must get the CPU before tools do, or a late teleop sample trips the 200 ms command
watchdog (DESIGN §6) and the arms stutter. A manifest names a level per service (by default one per
kind, see ``services.registry.KIND_PRIORITY``); the supervisor turns it into a niceness relative to its
own, and each service process sets it on itself first thing, before any thread exists (Linux keeps a
niceness per thread, and new threads inherit their creator's)."""

from __future__ import annotations

import os
from typing import Literal

Priority = Literal["control", "command", "normal", "tool"]
# Niceness relative to the supervisor's: a CFS weight ratio of about 9 (-10) and 3 (-5) over normal, and
# about a tenth (+10) for tools.
NICENESS_OFFSET: dict[str, int] = {"control": -10, "command": -5, "normal": 0, "tool": 10}
MIN_NICENESS, MAX_NICENESS = -20, 19


def niceness_for(priority: Priority, base: int) -> int:
    """The niceness a service of ``priority`` runs at beside a supervisor of niceness ``base``."""
    return max(MIN_NICENESS, min(MAX_NICENESS, base + NICENESS_OFFSET[priority]))


def apply_niceness(niceness: int) -> int:
    """Set this process's niceness (its calling thread's, inherited by the threads it starts later) and
    return the niceness it runs at. Raising a priority (a niceness below the current one) needs root or
    CAP_SYS_NICE: without, the process keeps the niceness it has and the caller says so."""
    try:
        os.setpriority(os.PRIO_PROCESS, 0, niceness)
    except PermissionError:  # EPERM or EACCES: not allowed to raise it
        pass
    return os.getpriority(os.PRIO_PROCESS, 0)
