"""The real `fesapp` command on a pseudo-terminal, its screen read as a therapist sees it.

`Terminal` starts the command with pexpect on a pty of a fixed size and feeds everything it
writes into a pyte VT100 screen; `wait_for` polls that screen (the real clock: Textual redraws
when it likes). Keys go one write at a time with a short pause, as typed: a burst of keys in one
write can arrive inside one read and Textual then takes a Tab for part of a paste.
"""

from __future__ import annotations

import os
import re
import shutil
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

import pexpect
import pyte

COLUMNS, LINES = 120, 40
KEY_PAUSE_S = 0.08
KEYS = {
    "enter": "\r",
    "tab": "\t",
    "space": " ",
    "escape": "\x1b",
    "down": "\x1b[B",
    "up": "\x1b[A",
    "backspace": "\x7f",
    "end": "\x1b[F",
    "home": "\x1b[H",
    **{f"ctrl+{c}": chr(ord(c) - 96) for c in "abcdefghijklmnopqrstuvwxyz"},
}


class ScreenTimeout(AssertionError):
    """What was awaited did not appear; the message holds the screen as it was."""


class Terminal:
    def __init__(self, args: list[str], env: dict[str, str], log: Path) -> None:
        self.log_path = log
        self._log = log.open("wb")
        self.screen = pyte.Screen(COLUMNS, LINES)
        self.stream = pyte.ByteStream(self.screen)
        full_env = dict(os.environ, TERM="xterm-256color", COLUMNS=str(COLUMNS), LINES=str(LINES))
        full_env.pop("TEXTUAL", None)
        full_env.update(env)
        self.child = pexpect.spawn(
            sys.executable,
            ["-m", "fesapp", *args],
            env=full_env,
            dimensions=(LINES, COLUMNS),
            timeout=0.1,
        )
        self.started = time.monotonic()

    # --- reading ----------------------------------------------------------------------------
    def pump(self, seconds: float = 0.0) -> None:
        """Read what the program wrote (for `seconds`, at least once) into the screen."""
        end = time.monotonic() + seconds
        while True:
            try:
                data = self.child.read_nonblocking(65536, timeout=0.05)
            except pexpect.TIMEOUT:
                data = b""
            except pexpect.EOF:
                return
            if data:
                self._log.write(data)
                self.stream.feed(data)
            if time.monotonic() >= end and not data:
                return

    def text(self) -> str:
        return "\n".join(line.rstrip() for line in self.screen.display)

    def flat(self) -> str:
        """The screen as one line of single spaces: a sentence wrapped over lines still reads."""
        return " ".join(self.text().split())

    def wait_for(
        self,
        what: str | re.Pattern[str] | Callable[[str], object],
        timeout: float = 30.0,
        *,
        label: str | None = None,
    ) -> str:
        """The flattened screen once it shows `what` (text, regex or predicate on the text)."""
        end = time.monotonic() + timeout
        while True:
            self.pump()
            flat = self.flat()
            if _matches(what, flat):
                return flat
            if not self.child.isalive():
                self.pump()
                raise ScreenTimeout(
                    f"fesapp exited ({self.child.exitstatus}) waiting for {label or what!r}:\n"
                    + self.text()
                )
            if time.monotonic() > end:
                raise ScreenTimeout(
                    f"not on screen after {timeout:g} s: {label or what!r}\n" + self.text()
                )
            time.sleep(0.05)

    def wait_any(self, choices: dict[str, str | re.Pattern[str]], timeout: float = 30.0) -> str:
        """The name of the first of `choices` that the screen shows."""
        found: list[str] = []

        def any_of(flat: str) -> bool:
            found[:] = [name for name, what in choices.items() if _matches(what, flat)]
            return bool(found)

        self.wait_for(any_of, timeout, label=" | ".join(map(str, choices.values())))
        return found[0]

    # --- typing -----------------------------------------------------------------------------
    def press(self, *keys: str) -> None:
        for key in keys:
            assert len(key) == 1 or key in KEYS, f"no such key: {key!r}"
            self.child.send(KEYS.get(key, key))
            time.sleep(KEY_PAUSE_S)
            self.pump()

    def find(self, text: str, *, after: str | None = None) -> tuple[int, int]:
        """(row, column) of `text` on the screen; with `after`, its first place below or right
        of where `after` is."""
        lines = self.screen.display
        start = (0, 0)
        if after is not None:
            start = self.find(after)
        for row in range(start[0], len(lines)):
            col = lines[row].find(text, start[1] + len(after or "") if row == start[0] else 0)
            if col >= 0:
                return row, col
        raise ScreenTimeout(
            f"{text!r} is not on the screen{f' after {after!r}' if after else ''}"
            + "\n"
            + self.text()
        )

    def click(self, text: str, *, after: str | None = None) -> None:
        """A left click on the middle of `text` (SGR mouse reports, which Textual enables)."""
        row, col = self.find(text, after=after)
        x, y = col + len(text) // 2 + 1, row + 1
        self.child.send(f"\x1b[<0;{x};{y}M")
        time.sleep(0.03)
        self.child.send(f"\x1b[<0;{x};{y}m")
        time.sleep(KEY_PAUSE_S)
        self.pump()

    def fill(self, label: str, value: str) -> None:
        """Replace the text of the input field right of (or below) `label`."""
        self.click("▊", after=label)  # the field's left edge
        self.press("end", *["backspace"] * 60)
        self.type(value)

    def type(self, text: str) -> None:
        self.press(*text)

    def close(self) -> int | None:
        if self.child.isalive():
            self.press("ctrl+q")
            deadline = time.monotonic() + 15
            while self.child.isalive() and time.monotonic() < deadline:
                self.pump(0.2)
        if self.child.isalive():
            self.child.terminate(force=True)
        self.pump()
        self.child.close()
        self._log.close()
        return self.child.exitstatus

    def keep_log(self, name: str) -> Path:
        """A copy of everything the program wrote, outside pytest's rotating temp folders."""
        folder = Path(tempfile.gettempdir()) / "fesapp-real-terminal"
        folder.mkdir(exist_ok=True)
        kept = folder / f"{name}.log"
        shutil.copyfile(self.log_path, kept)
        return kept


def _matches(what: str | re.Pattern[str] | Callable[[str], object], flat: str) -> bool:
    if isinstance(what, str):
        return " ".join(what.split()) in flat
    if isinstance(what, re.Pattern):
        return what.search(flat) is not None
    return bool(what(flat))
