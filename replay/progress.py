"""Progress on a terminal: tqdm when installed, else one rewritten stderr line; nothing when
stderr is not a TTY (pipes, CI, tests)."""

from __future__ import annotations

import sys
from typing import TextIO


class Progress:
    """``Progress(total, what)``; ``update(n, text)`` sets the count, ``close()`` ends it."""

    def __init__(self, total: int | None, what: str, stream: TextIO | None = None) -> None:
        self.stream = stream or sys.stderr
        self.total, self.what = total, what
        self.enabled = bool(getattr(self.stream, "isatty", lambda: False)())
        self._bar = None
        if self.enabled:
            try:
                from tqdm import tqdm
            except ImportError:  # pragma: no cover - depends on the environment
                tqdm = None
            if tqdm is not None:
                self._bar = tqdm(total=total, desc=what, file=self.stream, leave=False)

    def update(self, n: int, text: str = "") -> None:
        if not self.enabled:
            return
        if self._bar is not None:
            self._bar.n = n
            if text:
                self._bar.set_postfix_str(text, refresh=False)
            self._bar.refresh()
        else:
            of = f"/{self.total}" if self.total else ""
            self.stream.write(f"\r{self.what}: {n}{of} {text}\033[K")
            self.stream.flush()

    def stage(self, text: str) -> None:
        """A named step of a short sequence (no count)."""
        if not self.enabled:
            return
        if self._bar is not None:
            self._bar.set_description_str(f"{self.what}: {text}")
            self._bar.refresh()
        else:
            self.stream.write(f"\r{self.what}: {text}\033[K")
            self.stream.flush()

    def close(self) -> None:
        if not self.enabled:
            return
        if self._bar is not None:
            self._bar.close()
        else:
            self.stream.write("\r\033[K")
            self.stream.flush()

    def __enter__(self) -> Progress:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
