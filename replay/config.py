"""Estimator configuration files (TOML): what ``aliv tune -o`` writes, ``aliv estimate --config``
reads.

Tables ``[seed]``, ``[full]``, ``[altitude]`` and ``[ins]``; their keys are the field names of
:class:`~analysis.estimators.seed_ekf.SeedEkfConfig`,
:class:`~analysis.estimators.full_ekf.FullEkfConfig`,
:class:`~analysis.estimators.altitude_kf.AltitudeKfConfig` and
:class:`~analysis.estimators.ins_ekf.InsEkfConfig` (``q``, ``r``, ``r_acc``, ``r_mag``,
``r_pa2``, ``accel_noise``, ...), arrays for the tuple fields. The ``[ins]`` keys a file sets
win over the log's own EKF2 parameters. A field left out keeps its default; an unknown
table or key is an error naming it. Example::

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
from analysis.estimators.ins_ekf import PX4_PARAMS
from analysis.estimators.kinds import FORMER_NAMES
from replay.rerun import Configs

TABLES = ("seed", "full", "altitude", "ins")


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
    for old, new in FORMER_NAMES.items():  # a file written when the seed EKF was "paper"
        if old in data and new not in data:
            data[new] = data.pop(old)
    unknown = sorted(set(data) - set(TABLES))
    if unknown:
        raise ConfigError(f"{path}: unknown table [{unknown[0]}] (expected "
                          f"{', '.join(f'[{t}]' for t in TABLES)})")
    out = {}
    for table in TABLES:
        cfg = getattr(base, table)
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
        out[table] = dataclasses.replace(cfg, **changes)
        if table == "ins":  # what the file sets, a log's EKF2_* does not replace
            out[table] = out[table].fixing(changes)
    return Configs(**out)


def _toml_value(v: Any) -> str:
    if isinstance(v, tuple | list):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    return repr(float(v))


def dump_configs(configs: Configs, tables: tuple[str, ...] = TABLES,
                 keys: dict[str, tuple[str, ...]] | None = None, header: str = "") -> str:
    """TOML text of the given tables; ``keys`` limits each table to some fields (default: all
    fields that TOML can hold, i.e. not None)."""
    lines = [f"# {line}" for line in header.splitlines()] if header else []
    for table in tables:
        cfg = getattr(configs, table)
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


def params_lines(configs: Configs, estimator: str) -> list[tuple[str, float]]:
    """The estimator's Q and R as vehicle parameters (PX4-style names, checked against their
    limits): full EKF FEKF_Q_ANG, FEKF_Q_BIAS, FEKF_R_ACC, FEKF_R_MAG, FEKF_R_ACC_AID,
    FEKF_R_ACC_FLT (one value for the three axes: the first); seed EKF EKF_Q_PHI.. and
    EKF_R_AX..; altitude KF KF_ALT_*; INS EKF: PX4's EKF2_GYR_NOISE, EKF2_ACC_NOISE,
    EKF2_MAG_NOISE, EKF2_BARO_NOISE, EKF2_GPS_V_NOISE (it has its own height, so no KF_ALT_*)."""
    out: list[tuple[str, float]] = []
    if estimator == "full":
        c = configs.full
        out += [("FEKF_Q_ANG", c.q[0]), ("FEKF_Q_BIAS", c.q[3]), ("FEKF_R_ACC", c.r_acc[0]),
                ("FEKF_R_MAG", c.r_mag[0]), ("FEKF_R_ACC_AID", c.r_acc_aided[0]),
                ("FEKF_R_ACC_FLT", c.r_acc_flight)]
    elif estimator == "ins":  # PX4's own EKF2 parameters: a real PX4 takes them as they are
        out += [(PX4_PARAMS[f], getattr(configs.ins, f)) for f in
                ("gyro_noise", "accel_noise", "mag_noise_gauss", "baro_noise_m", "gps_vel_noise")]
        return [(name, check_param(name, float(v))) for name, v in out]
    elif estimator == "seed":
        c = configs.seed
        out += [(f"EKF_Q_{s}", v) for s, v in zip(("PHI", "THE", "PSI"), c.q, strict=True)]
        out += [(f"EKF_R_{s}", v) for s, v in zip(
            ("AX", "AY", "GX", "GY", "GZ", "PHIM", "THEM", "NZ"), c.r, strict=True)]
    else:
        raise ValueError(f"estimator {estimator!r}")
    a = configs.altitude
    out += [("KF_ALT_Q_VZ", a.q[0]), ("KF_ALT_Q_Z", a.q[1]), ("KF_ALT_R", a.r_pa2)]
    return [(name, check_param(name, float(v))) for name, v in out]
