"""Progress bars that appear only for runs longer than a couple of seconds."""
from __future__ import annotations

import sys

from tqdm import tqdm

SHOW_AFTER_S = 2.0


def progress_bar(iterable, enabled: bool | None = None, desc: str = "", **kwargs):
    """Wrap ``iterable`` in a tqdm bar on stderr.

    ``enabled=None`` shows the bar when stderr is a terminal, and only once
    the loop has run for :data:`SHOW_AFTER_S` seconds; ``False`` never shows it.
    """
    if enabled is None:
        enabled = sys.stderr.isatty()
    return tqdm(iterable, desc=desc, disable=not enabled, delay=SHOW_AFTER_S,
                leave=False, dynamic_ncols=True, **kwargs)
