"""The commands' one progress display: a tqdm line on stderr, only on a terminal.

``etoc simulate`` and ``etoc compare`` report ticks of the twin (``at``: tick k of n, one
line per trigger mode for compare), ``etoc tune`` its trials (``advance``). Off a
terminal there is none, so logs, pipes and ``--json`` output stay clean.
"""

from __future__ import annotations

import os
import sys
from typing import Any

__all__ = ["Progress", "progress"]


class Progress:
    """One line that redraws in place; a new label or total starts a new line."""

    def __init__(self, desc: str, unit: str, total: int | None = None) -> None:
        self._desc, self._unit = desc, unit
        self._bar: Any = None
        self._shown = ""
        if total is not None:
            self._open(desc, total)

    def _open(self, desc: str, total: int) -> None:
        from tqdm import tqdm

        size = os.get_terminal_size(sys.stderr.fileno())  # 0 x 0 on a pty nobody sized: tqdm
        self._bar = tqdm(  # then draws nothing, so fall back to 80 x 24
            total=total,
            desc=desc,
            unit=self._unit,
            file=sys.stderr,
            leave=False,
            ncols=size.columns or 80,
            nrows=size.lines or 24,
        )
        self._shown = desc

    def advance(self, n: int = 1) -> None:
        """``n`` more done (the total given at the start)."""
        if self._bar is not None:
            self._bar.update(n)

    def at(self, k: int, n: int, label: str = "") -> None:
        """``k`` of ``n`` done, under ``label`` (a trigger mode, say)."""
        desc = f"{self._desc} {label}".rstrip()
        if self._bar is None or desc != self._shown or n != self._bar.total:
            self.close()
            self._open(desc, n)
        self._bar.update(k - self._bar.n)

    def close(self) -> None:
        if self._bar is not None:
            self._bar.close()
            self._bar = None


def progress(desc: str, unit: str, total: int | None = None, *, quiet: bool = False):
    """A :class:`Progress` on a terminal, else ``None`` (``quiet``: none either)."""
    return None if quiet or not sys.stderr.isatty() else Progress(desc, unit, total)
