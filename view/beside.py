"""``--view`` of ``chorus teleop run`` and ``chorus demo``: ``chorus view`` of the live stack in a process
of its own beside them, which opens the Rerun viewer. Its own process, so that decoding and logging
images never take time from the command's loop."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

STOP_TIMEOUT_S = 10.0


def start_view(endpoint: str, robot: str, log: Path | None = None, save: Path | None = None,
               spawn: bool = True) -> subprocess.Popen:
    """Start viewing the stack whose router is at ``endpoint``: in the Rerun viewer (``spawn``) and/or into
    the .rrd file ``save``; its output goes to ``log`` (or is shown)."""
    output = open(log, "w") if log is not None else None
    try:
        return subprocess.Popen([sys.executable, "-m", "cli", "view", "--connect", endpoint, "--robot", robot,
                                 "--spawn" if spawn else "--no-spawn", *(["--save", str(save)] if save else [])],
                                stdout=output, stderr=subprocess.STDOUT if output else None)
    finally:
        if output is not None:
            output.close()  # the child holds its own descriptor


def stop_view(process: subprocess.Popen) -> None:
    """Stop the view (SIGTERM: it sends what it holds to the viewer, whose window stays open)."""
    if process.poll() is None:
        process.terminate()
        try:
            process.wait(STOP_TIMEOUT_S)
        except subprocess.TimeoutExpired:
            process.kill()
            process.wait()
