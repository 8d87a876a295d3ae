"""The registry of estimators: every command, the tuner and the live side read it.

An estimator is one :class:`~analysis.estimators.entry.Estimator` (its own module, as
``analysis/estimators/filters/full.py``) and one call to :func:`register`: the built-in ones
are registered at the end of this module. :func:`estimator` looks one up by name (old spellings
included: the seed's filter was "paper"), :func:`names` lists them for ``--estimator``,
:func:`live_names` those with a live block, :func:`listed` all of them as the command line
lists them (:mod:`.listing` says the same of the built-in ones without loading them: a new
built-in estimator is one line there too). :class:`Configs` carries one configuration per
estimator and the height filters', as a configuration file's tables do.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from analysis.estimators.altitude_kf import AltitudeKfConfig
from analysis.estimators.entry import Estimator, HeightConfigs
from analysis.estimators.filters import full, ins, seed
from analysis.estimators.height_kf import HeightKfConfig
from analysis.estimators.listing import Listed

_REGISTRY: dict[str, Estimator] = {}
_FORMER_NAMES: dict[str, str] = {}


class UnknownEstimator(ValueError):
    """A name no registered estimator has (one line naming the known ones)."""


def register(entry: Estimator, replace_existing: bool = False) -> Estimator:
    """Add an estimator (a name already taken is an error, unless ``replace_existing``: a
    test's variant of a built-in one, which keeps its place in :func:`names`); returns it."""
    previous = _REGISTRY.get(entry.name) if replace_existing else None
    taken = (set(_REGISTRY) | set(_FORMER_NAMES)) - (
        {previous.name, *previous.former_names} if previous is not None else set())
    clash = [n for n in (entry.name, *entry.former_names) if n in taken]
    if clash:
        raise ValueError(f"estimator {clash[0]!r} is registered already")
    if previous is not None:
        for old in previous.former_names:
            _FORMER_NAMES.pop(old, None)
    _REGISTRY[entry.name] = entry
    _FORMER_NAMES.update(dict.fromkeys(entry.former_names, entry.name))
    return entry


def unregister(name: str) -> None:
    """Take an estimator out again (a test's toy filter)."""
    entry = _REGISTRY.pop(name)
    for old in entry.former_names:
        _FORMER_NAMES.pop(old, None)


def canonical_estimator(name: str) -> str:
    """``name`` in today's spelling (``"paper"`` -> ``"seed"``); other names unchanged."""
    return _FORMER_NAMES.get(name, name)


def estimator(name: str) -> Estimator:
    """The registered estimator of that name (or old spelling); UnknownEstimator otherwise."""
    entry = _REGISTRY.get(canonical_estimator(name))
    if entry is None:
        raise UnknownEstimator(f"estimator {name!r}: expected one of {', '.join(_REGISTRY)}")
    return entry


def names() -> tuple[str, ...]:
    """Every registered estimator, in the order registered (``--estimator`` choices)."""
    return tuple(_REGISTRY)


def live_names() -> tuple[str, ...]:
    """The estimators with a live block (the ground station's, the simulated vehicle's)."""
    return tuple(n for n, e in _REGISTRY.items() if e.live is not None)


def listed() -> tuple[Listed, ...]:
    """Every registered estimator as the command line lists it (:mod:`.listing`, which reads
    this once the registry is loaded)."""
    return tuple(Listed(e.name, e.title, tuple(k.name for k in e.knobs), e.live is not None,
                        e.former_names) for e in _REGISTRY.values())


def live_estimator(name: str) -> Estimator:
    """The registered estimator of that name, which must have a live block."""
    entry = estimator(name)
    if entry.live is None:
        raise UnknownEstimator(f"estimator {name!r} runs offline only; live: "
                               f"{', '.join(live_names())}")
    return entry


@dataclass(frozen=True, init=False)
class Configs:
    """One configuration per estimator (those not given: the estimator's defaults) and the
    height filters' (``aliv estimate --config`` tables). ``Configs(full=FullEkfConfig(...))``."""

    altitude: AltitudeKfConfig
    height: HeightKfConfig
    filters: tuple[tuple[str, object], ...] = field(default=())

    def __init__(self, altitude: AltitudeKfConfig | None = None,
                 height: HeightKfConfig | None = None, **filters: object) -> None:
        given = {}
        for name, config in filters.items():
            entry = estimator(name)
            if name != entry.name:
                raise ValueError(f"configuration {name!r}: its name now is {entry.name!r}")
            if not isinstance(config, entry.config_type):
                raise TypeError(f"configuration {name!r}: expected {entry.config_type.__name__}"
                                f", got {type(config).__name__}")
            if config != entry.default_config():  # the defaults are implied: equal Configs
                given[name] = config
        object.__setattr__(self, "altitude", altitude or AltitudeKfConfig())
        object.__setattr__(self, "height", height or HeightKfConfig())
        object.__setattr__(self, "filters", tuple(sorted(given.items())))

    def of(self, name: str) -> object:
        """The configuration of estimator ``name`` (its defaults where none was given)."""
        entry = estimator(name)
        config = dict(self.filters).get(entry.name)
        return entry.default_config() if config is None else config

    def with_config(self, name: str, config: object) -> Configs:
        """These configurations with estimator ``name``'s replaced."""
        entry = estimator(name)
        return Configs(self.altitude, self.height, **{**dict(self.filters), entry.name: config})

    def with_heights(self, altitude: AltitudeKfConfig | None = None,
                     height: HeightKfConfig | None = None) -> Configs:
        return Configs(altitude or self.altitude, height or self.height, **dict(self.filters))

    @property
    def heights(self) -> HeightConfigs:
        return HeightConfigs(self.altitude, self.height)


# --- the built-in estimators, in the order --estimator lists them ---------------------------
register(full.ENTRY)
register(seed.ENTRY)
register(ins.ENTRY)
