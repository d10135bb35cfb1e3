"""Progress bar (images done, images/s, ETA) with rich; silent when disabled
or when stderr is not a terminal and CI logs would fill with redraws."""

from __future__ import annotations

import sys
import time

from rich.progress import (BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn,
                           TimeRemainingColumn)


class ProgressReporter:
    def __init__(self, total_images: int, enabled: bool = True, description: str = "rendering"):
        self.total = total_images
        self.enabled = enabled and total_images > 0
        self.description = description
        self.done = 0
        self._progress = None
        self._task = None
        self._t0 = time.perf_counter()
        self._last_line = 0.0

    def __enter__(self):
        if self.enabled and sys.stderr.isatty():
            self._progress = Progress(TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(),
                                      TextColumn("images"), TextColumn("{task.fields[rate]}"),
                                      TimeElapsedColumn(), TextColumn("ETA"), TimeRemainingColumn(),
                                      transient=False)
            self._progress.__enter__()
            self._task = self._progress.add_task(self.description, total=self.total, rate="")
        elif self.enabled:
            print(f"{self.description}: {self.total} images", file=sys.stderr, flush=True)
        return self

    def advance(self, n: int = 1) -> None:
        self.done += n
        elapsed = time.perf_counter() - self._t0
        rate = self.done / elapsed if elapsed > 0 else 0.0
        if self._progress is not None:
            self._progress.update(self._task, advance=n, rate=f"{rate:.2f} img/s")
        elif self.enabled and (time.perf_counter() - self._last_line > 10 or self.done == self.total):
            # plain lines for logs: at most one every 10 s
            self._last_line = time.perf_counter()
            eta = (self.total - self.done) / rate if rate > 0 else float("nan")
            print(f"  {self.done}/{self.total} images, {rate:.2f} img/s, ETA {eta:.0f} s",
                  file=sys.stderr, flush=True)

    def __exit__(self, *exc):
        if self._progress is not None:
            self._progress.__exit__(*exc)
        return False
