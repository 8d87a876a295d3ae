"""An estimator rerun over a flight's inputs, with the height filter that goes with it.

:func:`rerun` looks the estimator up in the registry (:mod:`analysis.estimators.registry`),
reruns its attitude filter with its innovations, and adds the height: the height filter
(barometer with its bias on the GNSS height, :mod:`analysis.estimators.height_kf`) where the
estimator asks for it and the flight has both, else the seed's altitude KF (33)-(35) on the
barometer; an estimator with its own height (the INS EKF) keeps its own.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from analysis.estimators.altitude_kf import AltitudeKfConfig, run_altitude_kf
from analysis.estimators.entry import RerunOptions
from analysis.estimators.height_kf import HeightKfConfig, run_height_kf
from analysis.estimators.inputs import SensorInputs, baro_heights, gnss_heights_on_baro
from analysis.estimators.registry import Configs, estimator
from analysis.estimators.results import AltitudeRun, InnovationGroup, Rerun


def rerun_altitude(inputs: SensorInputs, config: AltitudeKfConfig) -> AltitudeRun | None:
    """The altitude KF over the barometer: (t, z, z_dot, {"baro": innovations}) or None
    without one."""
    if inputs.pressure_pa is None or inputs.pressure_pa.size < 2:
        return None
    res = run_altitude_kf(config, inputs.baro_t, inputs.pressure_pa, store_cov=False,
                          innovations=True)
    group = InnovationGroup.fused("baro", res.t, res.innovations, ("z",))
    return res.t, res.z, res.z_dot, {"baro": group}


def rerun_height(inputs: SensorInputs, config: HeightKfConfig, altitude: AltitudeKfConfig,
                 use_velocity: bool = True) -> AltitudeRun | None:
    """The height filter (:mod:`analysis.estimators.height_kf`: barometer, GNSS height and
    the barometer's bias) where the flight has both, else None. The barometric z is (20)
    about the mean of the first ``altitude.init_samples`` readings, as the altitude KF's, and
    the GNSS heights are put in its frame (:func:`gnss_heights_on_baro`)."""
    baro = baro_heights(inputs, altitude)
    gnss_z = gnss_heights_on_baro(inputs, baro)
    if baro is None or gnss_z is None:
        return None
    bz = baro[1]
    vz_t = vz = None
    if use_velocity and inputs.velocity_ned is not None and inputs.velocity_valid is not None:
        ok = inputs.velocity_valid & np.isfinite(inputs.velocity_ned[:, 2])
        vz_t, vz = inputs.velocity_t[ok], inputs.velocity_ned[ok, 2]
    res = run_height_kf(config, inputs.baro_t, bz, inputs.gps_height_t, gnss_z,
                        inputs.gps_height_sigma, vz_t, vz)
    groups = {"baro": InnovationGroup.fused("baro", res.t, res.baro_innovations, ("z",)),
              "gps_height": InnovationGroup.fused("gps_height", res.gps_t,
                                                  res.gps_innovations, ("z",))}
    return res.t, res.z, res.z_dot, groups


def rerun(inputs: SensorInputs, name: str, configs: Configs | None = None,
          use_mag: bool = True, use_velocity: bool = True, altitude: bool = True) -> Rerun:
    """The registered estimator ``name`` with its height (module doc)."""
    configs = configs or Configs()
    entry = estimator(name)
    res = entry.rerun(inputs, configs.of(entry.name), configs.heights,
                      RerunOptions(use_mag=use_mag, use_velocity=use_velocity))
    if entry.height == "own":
        return res
    alt = None
    if altitude and entry.height == "height_kf":
        alt = rerun_height(inputs, configs.height, configs.altitude, use_velocity)
    if altitude and alt is None:
        alt = rerun_altitude(inputs, configs.altitude)
    if alt is None:
        notes = res.notes + (("altitude KF: no barometer in the log",) if altitude else ())
        return replace(res, notes=notes)
    zt, z, zd, groups = alt
    used = ("baro", "gps_height") if "gps_height" in groups else ("baro",)
    notes = res.notes + (("height: barometer with its bias on the GNSS height (WGS-84)",)
                         if "gps_height" in groups else ())
    return replace(res, z_t=zt, z=z, z_dot=zd, groups={**res.groups, **groups},
                   inputs_used=res.inputs_used + used, notes=notes)
