"""``--estimator``, as every command that takes one offers it: the registered estimators.

It reads :mod:`analysis.estimators.listing`, not the registry: the registry imports every
filter's kernels and numba with them, half a second that ``--help`` and a command's parsing
need not wait for (the command's ``run`` loads the registry when it reruns one).
"""

from __future__ import annotations

import argparse

from analysis.estimators import listing


def add_estimator_option(parser: argparse.ArgumentParser, what: str, *, live: bool = False,
                         knobs: bool = False, also: tuple[tuple[str, str], ...] = ()) -> None:
    """``--estimator``: the registered estimators (those with a live block when ``live``), each
    with its title (or, with ``knobs``, the knobs ``aliv tune`` searches), and ``also``'s
    (name, what) choices after them; the old spelling "paper" still means "seed"."""
    entries = [e for e in listing.listed() if e.live or not live]
    names = tuple(e.name for e in entries)
    text = [f"{e.name}: {', '.join(e.knobs)}" if knobs else f"{e.name}: {e.title}"
            for e in entries]
    text += [f"{n}: {about}" for n, about in also]
    parser.add_argument("--estimator", choices=(*names, *(n for n, _ in also)), default="full",
                        type=listing.canonical_estimator,
                        help=f"{what} ({'; '.join(text)}; default: full)")
