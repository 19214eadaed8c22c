"""A tqdm progress bar for commands (stderr; off when not a TTY or with --quiet)."""

from __future__ import annotations

import contextlib
import sys


@contextlib.contextmanager
def progress_bar(desc: str, quiet: bool = False, unit: str = "run"):
    """Yield a callback progress(done, total, label) for the library functions, or None."""
    if quiet or not sys.stderr.isatty():
        yield None
        return
    from tqdm import tqdm

    bar = None

    def progress(done: int, total: int, label: str) -> None:
        nonlocal bar
        if bar is None:
            bar = tqdm(total=total, desc=desc, unit=unit, file=sys.stderr, dynamic_ncols=True)
        if label:
            bar.set_postfix_str(label[-60:], refresh=False)
        bar.update(done - bar.n)

    try:
        yield progress
    finally:
        if bar is not None:
            bar.close()
