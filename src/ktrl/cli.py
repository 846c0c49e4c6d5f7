"""What every stage does around its one call into src/: arguments and errors."""

from __future__ import annotations

import argparse
import os
import sys
from collections.abc import Callable

from ktrl.errors import KtError


def stage_parser(description: str) -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(description=description)
    parser.add_argument("--params", default="params.yaml", help="the params file")
    return parser


def run_stage(main: Callable[[list[str] | None], None], argv: list[str] | None = None) -> None:
    """Run a stage's main; a KtError becomes one line on stderr and exit status 2."""
    try:
        main(argv)
    except KtError as e:
        print(f"error: {e}", file=sys.stderr)
        sys.exit(2)
    except KeyboardInterrupt:
        print("interrupted: the checkpoint kept so far resumes the next run", file=sys.stderr)
        sys.stdout.flush()
        sys.stderr.flush()
        # At once: the checkpoint is on disk and every output is written atomically, while the
        # teardown of emulator threads interrupted between sending actions and receiving the
        # step can wait for ever.
        os._exit(130)
