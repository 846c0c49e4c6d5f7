"""What every stage does around its one call into src/: arguments, errors and its log.

Each run's stdout and stderr are also appended to metrics/logs/<stage>.log (git-ignored), the
stage named as in dvc.yaml (DVC_STAGE, set by dvc) or else by its script. The log holds whole
lines: a progress bar redrawn with carriage returns leaves only its last state of each line.
"""

from __future__ import annotations

import argparse
import datetime
import os
import sys
from collections.abc import Callable
from pathlib import Path
from typing import IO, TextIO

from ktrl.errors import KtError

LOG_DIR = Path("metrics/logs")


class _LineLog:
    """Text written to a terminal, kept in a file as the terminal would show it: whole lines,
    a carriage return starting its line again."""

    def __init__(self, fh: IO[str]):
        self.fh, self.line = fh, ""

    def write(self, text: str) -> None:
        *done, self.line = (self.line + text).split("\n")
        for line in done:
            self.fh.write(line.rsplit("\r", 1)[-1] + "\n")

    def flush(self) -> None:
        if self.line.rsplit("\r", 1)[-1]:
            self.fh.write(self.line.rsplit("\r", 1)[-1] + "\n")
        self.line = ""
        self.fh.flush()


class _Tee:
    """A text stream that writes to `stream` and to a _LineLog."""

    def __init__(self, stream: TextIO, log: _LineLog):
        self.stream, self.log = stream, log

    def write(self, text: str) -> int:
        self.log.write(text)
        return self.stream.write(text)

    def flush(self) -> None:
        self.stream.flush()
        self.log.fh.flush()

    def __getattr__(self, name: str):  # isatty, fileno, encoding, ... of the real stream
        return getattr(self.stream, name)


def stage_name() -> str:
    """The dvc.yaml stage running this process (collect_memory@source style names keep their
    role), or the script's name outside dvc."""
    name = os.environ.get("DVC_STAGE") or Path(sys.argv[0]).stem or "stage"
    return name.replace("@", "-").replace(os.sep, "-").replace(":", "-")


def stage_parser(description: str) -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(description=description)
    parser.add_argument("--params", default="params.yaml", help="the params file")
    return parser


def run_stage(main: Callable[[list[str] | None], None], argv: list[str] | None = None,
              log_dir: Path | None = LOG_DIR) -> None:
    """Run a stage's main, its output also appended to log_dir/<stage>.log (None: no log); a
    KtError becomes one line on stderr and exit status 2."""
    fh = None
    if log_dir is not None:
        try:
            log_dir.mkdir(parents=True, exist_ok=True)
            fh = (log_dir / f"{stage_name()}.log").open("a", encoding="utf-8")
        except OSError:
            fh = None  # a read-only tree runs without a log
    out, err = sys.stdout, sys.stderr
    if fh is not None:
        log = _LineLog(fh)
        stamp = datetime.datetime.now().isoformat(timespec="seconds")
        args = sys.argv[1:] if argv is None else argv
        fh.write(f"== {stamp} {' '.join([Path(sys.argv[0]).name, *args])}\n")
        sys.stdout, sys.stderr = _Tee(out, log), _Tee(err, log)
    try:
        main(argv)
    except KtError as e:
        print(f"error: {e}", file=sys.stderr)
        _close(fh, out, err)
        sys.exit(2)
    except KeyboardInterrupt:
        print("interrupted: the checkpoint kept so far resumes the next run", file=sys.stderr)
        _close(fh, out, err)
        # At once: the checkpoint is on disk and every output is written atomically, while the
        # teardown of emulator threads interrupted between sending actions and receiving the
        # step can wait for ever.
        os._exit(130)
    except SystemExit:
        _close(fh, out, err)
        raise
    except BaseException:
        if fh is not None:  # the traceback goes to the log here, to the terminal by the interpreter
            import traceback

            sys.stdout.flush()
            sys.stderr.flush()
            fh.write(traceback.format_exc())
        _close(fh, out, err)
        raise
    _close(fh, out, err)


def _close(fh: IO[str] | None, out: TextIO, err: TextIO) -> None:
    """Flush both streams and the log, and put the real streams back."""
    sys.stdout.flush()
    sys.stderr.flush()
    if fh is not None:
        log = sys.stdout.log if isinstance(sys.stdout, _Tee) else None
        if log is not None:
            log.flush()
        fh.close()
    sys.stdout, sys.stderr = out, err
