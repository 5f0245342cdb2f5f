"""The operator's status on the terminal that runs a keyboard or a gamepad (``chorus teleop run``): the
device connected or not, the arms engaged, the grips, the head mode, thumbs or walking, and the last key
or button. On a terminal it is one line redrawn in place (log lines go above it); elsewhere (a pipe, a
file) it is a plain line per change."""

from __future__ import annotations

import os
import threading
from typing import TextIO

from teleop_service.operator_status import OperatorStatus

CLEAR_LINE = "\r\x1b[K"  # back to the line's start, and erase it
HEAD = {"off": "head fixed", "left": "head on left hand", "right": "head on right hand"}


def describe(device: str, status: OperatorStatus, last_input: str | None) -> str:
    """One line saying what the controller does with the operator's commands."""
    if status.connected:
        engaged = [side for side, on in (("left", status.left_clutch), ("right", status.right_clutch)) if on]
        parts = [f"{device} connected", f"engaged: {'+'.join(engaged) or 'none'}"]
    else:
        parts = [f"{device} DISCONNECTED: the robot holds"]
    parts += [f"grips L{status.left_grip:.2f} R{status.right_grip:.2f}", HEAD[status.head],
              "sticks: WALK" if status.walking else "sticks: thumbs"]
    if last_input is not None:
        parts.append(f"last {last_input}")
    return " | ".join(parts)


class StatusLine:
    """Writes the status to ``stream`` when it changes: in place when ``in_place`` (by default when the
    stream is a terminal), else as a line of its own. Safe to call from several threads."""

    def __init__(self, stream: TextIO, device: str, in_place: bool | None = None) -> None:
        self.stream, self.device = stream, device
        self.in_place = stream.isatty() if in_place is None else in_place
        self._shown: str | None = None
        self._last_input: str | None = None
        self._lock = threading.Lock()

    def show(self, status: OperatorStatus, last_input: str | None) -> None:
        """This tick's status; ``last_input`` None keeps the last one shown (a disconnected device has none)."""
        if last_input is not None:
            self._last_input = last_input
        text = describe(self.device, status, self._last_input)
        with self._lock:
            if text == self._shown:
                return
            self._shown = text
            self._draw()

    def _draw(self) -> None:
        if self.in_place:
            self.stream.write(CLEAR_LINE + self._fit(self._shown))
        else:
            self.stream.write(self._shown + "\n")
        self.stream.flush()

    def _fit(self, text: str) -> str:
        """Cut to the terminal's width: a wrapped line could not be redrawn in place."""
        try:
            columns = os.get_terminal_size(self.stream.fileno()).columns
        except (OSError, ValueError, AttributeError):  # not a real terminal (a test's buffer)
            return text
        if columns <= 0:  # a terminal that reports no size
            return text
        return text if len(text) < columns else text[:columns - 2] + "~"

    def log_stream(self, stream: TextIO) -> TextIO:
        """``stream`` for the log, so that log lines on the same terminal go above the status line
        instead of running into it."""
        return _AboveStatusLine(self, stream) if self.in_place else stream

    def write_above(self, stream: TextIO, text: str) -> int:
        """Write ``text`` to ``stream`` (the same terminal) above the status line: clear it, write, draw it again."""
        with self._lock:
            if self._shown is not None:
                self.stream.write(CLEAR_LINE)
                self.stream.flush()
            written = stream.write(text)
            stream.flush()
            if self._shown is not None:
                self._draw()
        return written

    def close(self) -> None:
        """End the line drawn in place, so what the terminal prints next starts on a line of its own."""
        with self._lock:
            if self.in_place and self._shown is not None:
                self.stream.write("\n")
                self.stream.flush()
            self._shown = None


class _AboveStatusLine:
    """A text stream that clears the status line before each write and draws it again after."""

    def __init__(self, status_line: StatusLine, stream: TextIO) -> None:
        self._status_line, self._stream = status_line, stream

    def write(self, text: str) -> int:
        return self._status_line.write_above(self._stream, text)

    def flush(self) -> None:
        self._stream.flush()
