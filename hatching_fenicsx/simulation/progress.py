"""Progress of a run on rank 0: a line rewritten in place on a terminal, or a line every
``LOG_SECONDS`` when the output goes to a file (nohup, a batch system), with the elapsed
wall time and an estimate of the time left to the end time or pressure if one is set."""

from __future__ import annotations

import math
import shutil
import sys
import time

#: seconds between progress lines when stderr is not a terminal
LOG_SECONDS = 60.0


def _clock(seconds: float) -> str:
    seconds = int(round(seconds))
    return f"{seconds // 3600}:{seconds // 60 % 60:02d}:{seconds % 60:02d}"


class Progress:
    """``enabled``: None decides by itself (rank 0 always; in place on a terminal, every
    ``LOG_SECONDS`` otherwise); False silences it.  ``t_end``: the run's end time [t_i], if finite."""

    def __init__(self, comm, label: str, enabled: bool | None = None, t_end: float = math.inf):
        self.enabled = enabled is not False and comm.rank == 0
        self.terminal = sys.stderr.isatty() if enabled is None else bool(enabled)
        self.label, self.t_end = label, t_end
        self.start = self.last = time.perf_counter()
        self._width = 0

    def _text(self, row: dict, elapsed: float) -> str:
        text = (f"{self.label}: step {row['step']:5d}  t {row['time']:9.4g} ({row['hours']:6.2f} h)  "
                f"p {row['pressure']:.5f}  V/V0 {row['volume_ratio']:7.4f}  dt {row['dt']:.2e}  "
                f"its {row['newton_its']}  rejected {row['rejected']}  elapsed {_clock(elapsed)}")
        if math.isfinite(self.t_end) and row["time"] > 0:
            text += f"  left ~{_clock(elapsed * max(self.t_end - row['time'], 0.0) / row['time'])}"
        return text

    def update(self, row: dict) -> None:
        """Show the recorded ``row`` (a tty: one line rewritten; else a line at most every minute)."""
        if not self.enabled:
            return
        now = time.perf_counter()
        if self.terminal:
            width = shutil.get_terminal_size((120, 24)).columns - 1
            text = self._text(row, now - self.start)[:width]
            self._width = max(self._width, len(text))
            sys.stderr.write("\r" + text.ljust(self._width))
        elif now - self.last >= LOG_SECONDS:
            sys.stderr.write(self._text(row, now - self.start) + "\n")
            self.last = now
        else:
            return
        sys.stderr.flush()

    def close(self) -> None:
        """End the display (on a terminal: the rewritten line is ended, and kept)."""
        if self.enabled and self.terminal and self._width:
            sys.stderr.write("\n")
            sys.stderr.flush()
