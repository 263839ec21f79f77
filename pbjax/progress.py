"""A dependency-free text progress bar, shared by the benchmark runner and the training loop."""

from __future__ import annotations

import sys
import time

__all__ = ["Progress"]


class Progress:
    """A small text progress bar on stderr (no dependency), updated once per finished unit."""

    def __init__(self, total: int, *, initial: int = 0, enabled: bool = True, stream=None, width: int = 28):
        self.total, self.done, self.enabled = int(total), int(initial), bool(enabled) and total > 0
        self.stream = stream or sys.stderr
        self.width, self.t0 = width, time.perf_counter()

    def update(self, n: int = 1, note: str = "") -> None:
        self.done += n
        if not self.enabled:
            return
        frac = self.done / max(self.total, 1)
        bar = "#" * int(round(frac * self.width))
        elapsed = time.perf_counter() - self.t0
        eta = elapsed / frac - elapsed if frac > 0 else float("nan")
        self.stream.write(
            f"\r[{bar:<{self.width}}] {self.done}/{self.total} {elapsed:6.1f}s eta {eta:6.1f}s {note[:40]:<40}"
        )
        if self.done >= self.total:
            self.stream.write("\n")
        self.stream.flush()

    def close(self) -> None:
        """Ends the line if the bar stopped before its total (an interrupted or capped run)."""
        if self.enabled and self.done < self.total:
            self.stream.write("\n")
            self.stream.flush()
