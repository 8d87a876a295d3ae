"""Estimator configuration files (TOML): what ``aliv tune -o`` writes, ``aliv estimate --config``
reads.

One table per registered estimator (``[full]``, ``[seed]``, ``[ins]``: its
:attr:`~analysis.estimators.entry.Estimator.config_type`, as
:class:`~analysis.estimators.full_ekf.FullEkfConfig`) and ``[altitude]``
(:class:`~analysis.estimators.altitude_kf.AltitudeKfConfig`); their keys are the field names
(``q``, ``r``, ``r_acc``, ``r_mag``, ``r_pa2``, ``accel_noise``, ...), arrays for the tuple
fields. What a file sets is the user's (``Estimator.owned_by_user``: the ``[ins]`` keys win
over the log's own EKF2 parameters). A field left out keeps its default; an unknown table or
key is an error naming it. Example::

    [full]
    q = [1e-05, 1e-05, 1e-05, 1e-07, 1e-07, 1e-07]
    r_acc = [0.25, 0.25, 0.25]

:func:`params_lines` gives the same values as vehicle parameters (``NAME VALUE`` lines,
:mod:`analysis.control.flight_params` names), the file ``aliv params push`` sends.
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
from pathlib import Path
from typing import Any

from analysis.control.flight_params import check_param
from analysis.estimators.registry import Configs, canonical_estimator, estimator, names

#: The height filter's table, beside one per registered estimator.
ALTITUDE = "altitude"


def table_names() -> tuple[str, ...]:
    """Every table a configuration file may hold."""
    return (*names(), ALTITUDE)


def _table(configs: Configs, table: str) -> object:
    return configs.altitude if table == ALTITUDE else configs.of(table)


class ConfigError(ValueError):
    """A configuration file that cannot be used (one line naming the problem)."""


def _convert(path: Path, table: str, f: dataclasses.Field, value: Any) -> Any:
    where = f"{path}: [{table}] {f.name}"
    default = f.default
    if isinstance(value, list):
        if not all(isinstance(v, int | float) and not isinstance(v, bool) for v in value):
            raise ConfigError(f"{where}: expected numbers, got {value!r}")
        if isinstance(default, tuple) and len(value) != len(default):
            raise ConfigError(f"{where}: expected {len(default)} values, got {len(value)}")
        out = tuple(float(v) for v in value)
        if not all(math.isfinite(v) for v in out):
            raise ConfigError(f"{where}: values must be finite")
        return out
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise ConfigError(f"{where}: expected a number or an array, got {value!r}")
    if isinstance(default, tuple):
        raise ConfigError(f"{where}: expected an array of {len(default)} numbers")
    if isinstance(default, int) and not isinstance(default, bool):
        if float(value) != int(value):
            raise ConfigError(f"{where}: expected an integer, got {value!r}")
        return int(value)
    if not math.isfinite(float(value)):
        raise ConfigError(f"{where}: must be finite")
    return float(value)


def load_configs(path: str | Path, base: Configs | None = None) -> Configs:
    """The configurations a TOML file describes (fields it leaves out: ``base``'s)."""
    path = Path(path)
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except OSError as exc:
        raise ConfigError(f"{path}: cannot read ({exc.strerror or exc})") from None
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise ConfigError(f"{path}: not TOML ({exc})") from None
    base = base or Configs()
    for old in list(data):  # a file written when the seed EKF was "paper"
        new = canonical_estimator(old)
        if new != old and new not in data:
            data[new] = data.pop(old)
    known = table_names()
    unknown = sorted(set(data) - set(known))
    if unknown:
        raise ConfigError(f"{path}: unknown table [{unknown[0]}] (expected "
                          f"{', '.join(f'[{t}]' for t in known)})")
    out = base
    for table in known:
        cfg = _table(base, table)
        values = data.get(table, {})
        if not isinstance(values, dict):
            raise ConfigError(f"{path}: {table} must be a table")
        fields = {f.name: f for f in dataclasses.fields(cfg)}
        changes = {}
        for key, value in values.items():
            if key not in fields:
                raise ConfigError(f"{path}: [{table}] unknown key {key!r} (known: "
                                  f"{', '.join(fields)})")
            changes[key] = _convert(path, table, fields[key], value)
        cfg = dataclasses.replace(cfg, **changes)
        if table == ALTITUDE:
            out = out.with_heights(altitude=cfg)
        else:  # what the file sets, the log does not replace
            out = out.with_config(table, estimator(table).owned_by_user(cfg, changes))
    return out


def _toml_value(v: Any) -> str:
    if isinstance(v, tuple | list):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    return repr(float(v))


def dump_configs(configs: Configs, tables: tuple[str, ...] | None = None,
                 keys: dict[str, tuple[str, ...]] | None = None, header: str = "") -> str:
    """TOML text of the given tables (default: all, :func:`table_names`); ``keys`` limits each
    table to some fields (default: all fields that TOML can hold, i.e. not None)."""
    lines = [f"# {line}" for line in header.splitlines()] if header else []
    for table in tables or table_names():
        cfg = _table(configs, table)
        names = (keys or {}).get(table) or tuple(f.name for f in dataclasses.fields(cfg)
                                                 if f.name != "fixed")
        if lines:
            lines.append("")
        lines.append(f"[{table}]")
        for name in names:
            value = getattr(cfg, name)
            if value is not None:
                lines.append(f"{name} = {_toml_value(value)}")
    return "\n".join(lines) + "\n"


def params_lines(configs: Configs, name: str) -> list[tuple[str, float]]:
    """The estimator's Q and R as vehicle parameters (:attr:`Estimator.parameters`, checked
    against their limits): full EKF FEKF_Q_ANG, FEKF_Q_BIAS, FEKF_R_ACC, FEKF_R_MAG,
    FEKF_R_ACC_AID, FEKF_R_ACC_FLT; seed EKF EKF_Q_PHI.. and EKF_R_AX..; INS EKF: PX4's
    EKF2_GYR_NOISE, EKF2_ACC_NOISE, EKF2_MAG_NOISE, EKF2_BARO_NOISE, EKF2_GPS_V_NOISE; with the
    altitude KF's KF_ALT_* for an estimator without its own height."""
    entry = estimator(name)
    out = list(entry.parameters(configs.of(entry.name)))
    if entry.height != "own":
        a = configs.altitude
        out += [("KF_ALT_Q_VZ", a.q[0]), ("KF_ALT_Q_Z", a.q[1]), ("KF_ALT_R", a.r_pa2)]
    return [(param, check_param(param, float(v))) for param, v in out]
