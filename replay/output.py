"""The rerun estimates as CSV or MCAP (``aliv estimate -o OUT.csv|OUT.mcap``).

Rows at the IMU times (every ``step``-th sample), columns: ``t_s`` (s from the first IMU
sample), ``t_log_s`` (the log's own time base), ``roll_rad pitch_rad yaw_rad`` (yaw wrapped),
``z_m z_dot_m_s`` (altitude KF, NED down, the last estimate at or before t; NaN before the
first), then the reference ``ref_roll_rad ref_pitch_rad ref_yaw_rad ref_z_m`` (interpolated,
NaN where it has none; ref_z shifted as for the RMSE).

MCAP (:class:`flightdata.recording.writer.Recorder`): ``/tf`` and ``/pose`` of the estimate (NED
position (0, 0, z), the estimated attitude) so that Foxglove's 3D panel shows it, and JSON
topics ``/mavlink/ALIV_ESTIMATE`` (the row above) and ``/mavlink/ALIV_REFERENCE`` (the
reference's values); log times are the log's own time stamps (ns).
"""

from __future__ import annotations

import math
import os
import shutil
import tempfile
from collections.abc import Callable
from pathlib import Path

import numpy as np

from analysis.estimators.results import Rerun
from flightdata.recording.writer import Recorder
from replay.metrics import euler_to_quat, reference_on
from replay.references import Reference

COLUMNS = ("t_s", "t_log_s", "roll_rad", "pitch_rad", "yaw_rad", "z_m", "z_dot_m_s",
           "ref_roll_rad", "ref_pitch_rad", "ref_yaw_rad", "ref_z_m")


def estimate_table(res: Rerun, ref: Reference | None, log_time: Callable[[np.ndarray], np.ndarray],
                   step: int = 1, z_offset: float = 0.0) -> np.ndarray:
    """The rows (M, len(COLUMNS)); ``log_time`` maps the rerun's times onto the log's own
    time base (:meth:`replay.rerun.SensorInputs.log_time`: the log's clock even where the
    rerun ran on the vehicle's)."""
    k = np.arange(0, res.t.size, max(1, step))
    t = res.t[k]
    out = np.full((k.size, len(COLUMNS)), np.nan)
    out[:, 0], out[:, 1] = t, log_time(t)
    out[:, 2:5] = res.angles[k]
    out[:, 4] = (out[:, 4] + math.pi) % (2.0 * math.pi) - math.pi
    if res.z is not None:
        j = np.searchsorted(res.z_t, t, side="right") - 1
        ok = j >= 0
        out[ok, 5], out[ok, 6] = res.z[j[ok]], res.z_dot[j[ok]]
    if ref is not None:
        out[:, 7:10] = reference_on(t, ref)
        if ref.z is not None:
            inside = (t >= ref.z_t[0]) & (t <= ref.z_t[-1])
            out[inside, 10] = np.interp(t[inside], ref.z_t, ref.z) + z_offset
    return out


def write_csv(path: Path, rows: np.ndarray) -> None:
    np.savetxt(path, rows, delimiter=",", header=",".join(COLUMNS), comments="", fmt="%.9g")


def write_mcap(path: Path, rows: np.ndarray, estimator: str, log: str) -> None:
    """Record the rows with the ground station's Recorder into the file ``path``."""
    path = Path(path)
    tmp = Path(tempfile.mkdtemp(prefix=".aliv-estimate-", dir=path.parent))
    try:
        rec = Recorder(tmp, prefix="estimate", fsync_interval_s=None,
                       rotate_bytes=2**62, metadata={"estimator": estimator, "log": log})
        with rec:
            for r in rows:
                t_ns = int(round(r[1] * 1e9)) if math.isfinite(r[1]) and r[1] >= 0 else 0
                z = r[5] if math.isfinite(r[5]) else 0.0
                rec.pose(t_ns, 1, (0.0, 0.0, z), tuple(euler_to_quat(r[2:5])))
                rec.message(t_ns, "ALIV_ESTIMATE", {
                    "estimator": estimator, "roll": r[2], "pitch": r[3], "yaw": r[4],
                    "z": r[5], "z_dot": r[6]}, 1, 0)
                if np.any(np.isfinite(r[7:11])):
                    rec.message(t_ns, "ALIV_REFERENCE", {
                        "roll": r[7], "pitch": r[8], "yaw": r[9], "z": r[10]}, 1, 0)
        (produced,) = rec.paths
        os.replace(produced, path)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
