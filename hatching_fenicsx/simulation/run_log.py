"""``run.log``: the package's log records of one run, written into its folder on rank 0 while it runs."""

from __future__ import annotations

import logging
import os
import sys
from contextlib import contextmanager
from pathlib import Path

log = logging.getLogger(__name__)

#: the log's file name in a run folder, and the package whose loggers it takes
RUN_LOG = "run.log"
PACKAGE = __name__.partition(".")[0]
FORMAT = "%(asctime)s %(levelname)s %(name)s: %(message)s"


class _FileHandler(logging.FileHandler):
    """A file handler whose failed write (a full disk) loses the record quietly: the run's own writes name the
    disk's state in one line, a traceback per record would bury it."""

    def handleError(self, record: logging.LogRecord) -> None:  # noqa: N802 (logging's name)
        pass


def _is_stderr(path: Path) -> bool:
    """Whether this process's stderr is already the file ``path`` (a sweep's, refine's or validate's run, whose
    whole output its parent sends there)."""
    try:
        return os.path.samestat(os.fstat(sys.stderr.fileno()), os.stat(path))
    except (OSError, ValueError, AttributeError):  # no such file yet, or stderr without a file (captured)
        return False


@contextmanager
def run_log(out_dir: Path, rank: int, resume: bool):
    """While the block runs, the records of the package's loggers (at their level: INFO, with -v DEBUG, with -q
    WARNING) go to ``out_dir/run.log`` too, on rank 0: a new run's from its start, a resumed run's after those
    of its earlier sessions; the folder is made if need be.  Not where stderr already is that file; a log that
    cannot be opened in its folder is warned about once and the run goes on."""
    path = Path(out_dir) / RUN_LOG
    package = logging.getLogger(PACKAGE)
    handler, handlers = None, []
    if rank == 0 and not _is_stderr(path):
        try:
            path.parent.mkdir(parents=True, exist_ok=True)  # (the Recorder makes it too; the log starts first)
            handler = _FileHandler(path, mode="a" if resume else "w", encoding="utf-8")
        except OSError as exc:  # a folder that cannot be made: the run's own first write names it
            if path.parent.is_dir():
                log.warning("%s cannot be written (%s): the run goes on without it", path, exc.strerror or exc)
        else:
            handler.setFormatter(logging.Formatter(FORMAT))
            # logging not configured (a library call): its warnings still reach stderr as they would without
            # this handler (logging.lastResort serves only loggers without any)
            handlers = [handler, *([logging.lastResort] if not package.hasHandlers() and logging.lastResort else [])]
            for h in handlers:
                package.addHandler(h)
    try:
        yield
    finally:
        for h in handlers:
            package.removeHandler(h)
        if handler is not None:
            try:
                handler.close()
            except OSError:  # its last records lost on a full disk: the run's own error says so
                pass
