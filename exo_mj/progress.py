"""A small progress bar on stderr for long runs (a line every few seconds when stderr is not a terminal)."""

import sys
import time


class Progress:
    """Progress of a simulated interval: ``update(t_sim)``; shows %, simulated time and the real-time factor."""

    def __init__(self, label, total, stream=None, min_interval=0.25, unit="s"):
        self.label = label
        self.unit = unit
        self.total = float(total)
        self.stream = stream or sys.stderr
        self.tty = getattr(self.stream, "isatty", lambda: False)()
        self.start = time.perf_counter()
        self.last = 0.0
        self.min_interval = min_interval if self.tty else 10.0
        self.shown = False

    def update(self, done, force=False):
        now = time.perf_counter()
        if not force and now - self.last < self.min_interval:
            return
        if not force and not self.tty and now - self.start < 3.0:
            return  # short runs stay quiet in logs
        self.last = now
        frac = min(max(done / self.total, 0.0), 1.0) if self.total > 0 else 1.0
        wall = now - self.start
        rtf = done / wall if wall > 0 else 0.0
        bar = "#" * int(30 * frac) + "." * (30 - int(30 * frac))
        if self.unit == "s":
            msg = f"{self.label} [{bar}] {100 * frac:5.1f} %  t = {done:.2f}/{self.total:.2f} s  {rtf:.2f}x real time"
        else:
            msg = f"{self.label} [{bar}] {100 * frac:5.1f} %  {done:.0f}/{self.total:.0f} {self.unit}  {rtf:.1f} {self.unit}/s"
        if self.tty:
            self.stream.write("\r" + msg)
        else:
            self.stream.write(msg + "\n")
        self.stream.flush()
        self.shown = True

    def close(self, done):
        if self.shown or time.perf_counter() - self.start > 3.0:
            self.update(done, force=True)
            if self.tty:
                self.stream.write("\n")
