"""Progress reporting shared by every long-running stage.

A progress callback is any callable ``progress(stage: str, fraction: float) -> None`` where
``fraction`` runs from 0 to 1 within the stage.  It may raise :class:`~bridgetwin_core.errors.Cancelled`
to stop the work (the Blender add-on does this when the user presses Esc).  ``None`` means silent.
"""

from __future__ import annotations

import sys
import time
from typing import Callable, Optional

ProgressCallback = Callable[[str, float], None]


def silent(stage: str, fraction: float) -> None:  # noqa: ARG001 - the callback signature
    """A progress callback that does nothing."""


def report(progress: Optional[ProgressCallback], stage: str, fraction: float) -> None:
    """Call ``progress`` if one was given."""
    if progress is not None:
        progress(stage, fraction)


class StderrProgress:
    """Prints ``[  12%] stage`` lines on stderr, at most one per stage per 5 % step."""

    def __init__(self, stream=None, min_interval: float = 0.5):
        self.stream = stream if stream is not None else sys.stderr
        self.min_interval = min_interval
        self._last: tuple[str, int] | None = None
        self._t = 0.0

    def __call__(self, stage: str, fraction: float) -> None:
        step = int(max(0.0, min(1.0, fraction)) * 20)
        now = time.monotonic()
        if self._last is not None and self._last[0] == stage:
            if step == self._last[1] or (step < 20 and now - self._t < self.min_interval):
                return
        self._last = (stage, step)
        self._t = now
        print(f"[{step * 5:3d}%] {stage}", file=self.stream, flush=True)
