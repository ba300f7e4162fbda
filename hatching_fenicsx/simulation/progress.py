"""Progress of a run on rank 0: a line rewritten in place on a terminal (fitted to its width: the least
needed parts left out first, the elapsed time and the time left kept), or a line every ``LOG_SECONDS`` when
the output goes to a file (nohup, a batch system), with the elapsed wall time and an estimate of the time
left to the run's end time (or pressure) or end volume if one is set."""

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


def done_fraction(row: dict, t_end: float, volume_end: float) -> float | None:
    """How far the run is to its nearest end, 0 to 1: t / t_end, or ln(V/V0) / ln(volume_end) (a volume
    grows roughly exponentially near the end), the larger; None when neither end is set."""
    fractions = []
    if math.isfinite(t_end) and t_end > 0:
        fractions.append(row["time"] / t_end)
    if math.isfinite(volume_end) and row["volume_ratio"] > 0:
        fractions.append(math.log(row["volume_ratio"]) / math.log(volume_end))
    return min(max(fractions), 1.0) if fractions else None


def time_left(elapsed: float, start: float, now: float) -> float | None:
    """Wall seconds left at the rate so far: ``elapsed`` seconds took the run from ``start`` to ``now`` (done
    fractions); None before it has moved."""
    if now <= start or elapsed <= 0:
        return None
    return elapsed * (1.0 - now) / (now - start)


#: the parts of a progress line, most needed first: what a line too wide for the terminal leaves out last (on
#: 80 columns: the run's label, the step and the solver's counts)
PART_ORDER = ("time", "elapsed", "left", "pressure", "volume", "label", "step", "dt", "its", "rejected")


class Progress:
    """``enabled``: None decides by itself (rank 0 always; in place on a terminal, every
    ``LOG_SECONDS`` otherwise); False silences it.  ``t_end``: the run's end time [t_i], ``volume_end`` its
    end V/V0, if finite (the time left is estimated from them); ``first_row``: the history row the run starts
    from now (a resumed run's last; default t = 0, V/V0 = 1), the time left is at this process's rate."""

    def __init__(self, comm, label: str, enabled: bool | None = None, t_end: float = math.inf,
                 volume_end: float = math.inf, first_row: dict | None = None):
        self.enabled = enabled is not False and comm.rank == 0
        self.terminal = sys.stderr.isatty() if enabled is None else bool(enabled)
        self.label, self.t_end, self.volume_end = label, t_end, volume_end
        self.start = self.last = time.perf_counter()
        self._width = 0
        self._first_done = done_fraction(first_row or {"time": 0.0, "volume_ratio": 1.0}, t_end, volume_end)

    def _parts(self, row: dict, elapsed: float) -> dict:
        """The line's parts (``PART_ORDER``), each its text."""
        done = done_fraction(row, self.t_end, self.volume_end)
        parts = {"label": f"{self.label}:", "step": f"step {row['step']:5d}",
                 "time": f"t {row['time']:9.4g} ({row['hours']:6.2f} h)", "pressure": f"p {row['pressure']:.5f}",
                 "volume": f"V/V0 {row['volume_ratio']:7.4f}", "dt": f"dt {row['dt']:.2e}",
                 "its": f"its {row['newton_its']}", "rejected": f"rejected {row['rejected']}",
                 "elapsed": f"elapsed {_clock(elapsed)}"}
        left = time_left(elapsed, self._first_done, done) if done is not None and self._first_done is not None \
            else None
        if left is not None:
            parts["left"] = f"left ~{_clock(left)}"
        return parts

    def _text(self, row: dict, elapsed: float, width: int | None = None) -> str:
        """The progress line of ``row``; with ``width``, the most needed parts that fit in it."""
        parts = self._parts(row, elapsed)
        kept = [name for name in PART_ORDER if name in parts]
        line = lambda names: "  ".join(parts[n] for n in sorted(names, key=list(parts).index))  # noqa: E731
        while width is not None and len(line(kept)) > width and len(kept) > 1:
            kept.pop()
        return line(kept)[:width] if width is not None else line(kept)

    def update(self, row: dict) -> None:
        """Show the recorded ``row`` (a tty: one line rewritten; else a line at most every minute)."""
        if not self.enabled:
            return
        now = time.perf_counter()
        if self.terminal:
            width = shutil.get_terminal_size((120, 24)).columns - 1
            text = self._text(row, now - self.start, width)
            self._width = min(max(self._width, len(text)), width)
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
