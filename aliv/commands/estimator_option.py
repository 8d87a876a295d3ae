"""``--estimator``, as every command that takes one offers it: the registered estimators.

A module of its own, so that the commands without one (``aliv logs``, ``aliv params``...) do
not import the registry and the filters' kernels it brings.
"""

from __future__ import annotations

import argparse

from analysis.estimators import registry


def add_estimator_option(parser: argparse.ArgumentParser, what: str, *, live: bool = False,
                         knobs: bool = False, also: tuple[tuple[str, str], ...] = ()) -> None:
    """``--estimator``: the registered estimators (those with a live block when ``live``), each
    with its title (or, with ``knobs``, the knobs ``aliv tune`` searches), and ``also``'s
    (name, what) choices after them; the old spelling "paper" still means "seed"."""
    names = registry.live_names() if live else registry.names()
    listing = [f"{n}: {', '.join(k.name for k in registry.estimator(n).knobs)}" if knobs
               else f"{n}: {registry.estimator(n).title}" for n in names]
    listing += [f"{n}: {about}" for n, about in also]
    parser.add_argument("--estimator", choices=(*names, *(n for n, _ in also)), default="full",
                        type=registry.canonical_estimator,
                        help=f"{what} ({'; '.join(listing)}; default: full)")
