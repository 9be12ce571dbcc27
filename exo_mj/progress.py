"""Progress bars on stderr (tqdm): simulated time with the real-time factor, frames per second for videos.

On a terminal the bar redraws in place; in a log (stderr not a terminal) it writes a whole line every 10 s, the
first after 3 s, and nothing at all for shorter work.
"""

from __future__ import annotations

import sys
import time

from tqdm import tqdm

_LOG_FIRST_S, _LOG_EVERY_S = 3.0, 10.0


class _Lines:
    """A stream for tqdm that turns its in-place redraws into whole lines (logs, pipes, CI)."""

    def __init__(self, stream):
        self.stream = stream

    def write(self, text):
        text = text.replace("\r", "").rstrip("\n")
        if text.strip():
            self.stream.write(text + "\n")

    def flush(self):
        self.stream.flush()


class Progress:
    """Progress of a simulated interval (``unit="s"``) or of a count of frames (``unit="frames"``).

    ``update(done)`` with the simulated time (s) or the frames done. The bar starts at the first update, so its
    rate is that of the stepping loop alone; for simulated seconds it shows the real-time factor.
    """

    def __init__(self, label, total, stream=None, unit="s"):
        self.label = label
        self.total = float(total)
        self.unit = unit
        self.stream = stream or sys.stderr
        self.tty = getattr(self.stream, "isatty", lambda: False)()
        self.bar = None
        self.done = 0.0

    def _open(self):
        what = "t = {n:.2f}/{total:.2f} s" if self.unit == "s" else "{n:.0f}/{total:.0f} frames"
        self.bar = tqdm(total=self.total, desc=self.label, unit=self.unit, leave=True,
                        bar_format="{desc} {percentage:5.1f}%|{bar:30}| " + what + "{postfix}, {remaining} left",
                        file=self.stream if self.tty else _Lines(self.stream), mininterval=0.25,
                        ncols=120, delay=0.0 if self.tty else 1e9)  # logs: lines written below
        self.started = self.last_line = time.perf_counter()
        self.logged = False

    def _rate(self):
        wall = time.perf_counter() - self.started
        rate = self.done / wall if wall > 0 else 0.0
        return f"{rate:.2f}x real time" if self.unit == "s" else f"{rate:.1f} frames/s"

    def update(self, done, force=False):
        if self.bar is None:
            self._open()
        step = min(max(done, 0.0), self.total) - self.done
        self.done += max(step, 0.0)
        self.bar.set_postfix_str(self._rate(), refresh=False)
        self.bar.update(max(step, 0.0))
        if not self.tty:
            now = time.perf_counter()
            due = _LOG_EVERY_S if self.logged else _LOG_FIRST_S
            if force or now - (self.last_line if self.logged else self.started) >= due:
                self.bar.refresh()
                self.logged, self.last_line = True, now
        elif force:
            self.bar.refresh()

    def close(self, done=None):
        if self.bar is None:
            return
        if done is not None:
            self.update(done)
        self.bar.set_postfix_str(self._rate(), refresh=False)
        if not self.tty:
            if self.logged or time.perf_counter() - self.started >= _LOG_FIRST_S:
                self.bar.refresh()  # the final line
            self.bar.disable = True  # tqdm's own closing line would repeat it
        self.bar.close()
