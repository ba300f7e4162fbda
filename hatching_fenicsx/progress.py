"""A one-line progress display on a terminal (rank 0 only); silent when not on a terminal."""

from __future__ import annotations

import sys


class Progress:
    def __init__(self, comm, label: str, enabled: bool | None = None):
        if enabled is None:
            enabled = sys.stderr.isatty()
        self.enabled = enabled and comm.rank == 0
        self.label = label
        self._width = 0

    def update(self, row: dict) -> None:
        if not self.enabled:
            return
        text = (f"{self.label}: step {row['step']:5d}  t {row['time']:9.4g} ({row['hours']:6.2f} h)  "
                f"p {row['pressure']:.5f}  V/V0 {row['volume_ratio']:7.4f}  dt {row['dt']:.2e}  "
                f"its {row['newton_its']}  rejected {row['rejected']}")
        self._width = max(self._width, len(text))
        sys.stderr.write("\r" + text.ljust(self._width))
        sys.stderr.flush()

    def close(self) -> None:
        if self.enabled and self._width:
            sys.stderr.write("\n")
            sys.stderr.flush()
