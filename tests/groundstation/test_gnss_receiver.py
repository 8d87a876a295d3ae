"""The simulated GNSS receiver, as the ground station reads it, and the sensor noise the
simulated vehicle states as PX4's EKF2 parameters.

* ``TelemetryBuilder._gps_raw_int``: the fix is the truth (the controller's estimate where the
  source knows no truth) plus white noise of the accuracies GPS_RAW_INT reports (h_acc, v_acc,
  vel_acc of ``analysis.model.sensors``), drawn from the fix's time stamp: the same fix on
  every link and in every run.
* The station's decoder reads GPS_RAW_INT's time_usec as "Unix epoch or time since boot": a
  boot stamp gets t_boot_s and a ground time through the vehicle's clock sync, which it does
  not feed; a Unix stamp gets no boot time and the reception time.
* ``SimulatedVehicle`` sets the EKF2_* noise parameters from its own SensorConfig, unless
  the caller's params name them.

Everything runs in this process: the vehicle is stepped by the test, the station is fed bytes
with a fake clock (as ``tests/groundstation/test_station.py`` does). The statistical
tolerances are four standard errors of the figure checked; the draws are seeded, so each
check is deterministic.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from analysis.control.flight_params import PARAM_SPECS, sensor_noise_params
from analysis.model.battery import SimulatedBattery
from analysis.model.sensors import GNSS_H_ACC_M, GNSS_V_ACC_M, GNSS_VEL_ACC_M_S, SensorConfig
from analysis.model.state import X_POS, Z_POS
from analysis.simulation.vehicle import SimulatedVehicle
from flightdata.mavlink.dialect import mavlink
from groundstation.autopilot.sources import SimulatedSource
from groundstation.autopilot.streams import TelemetryBuilder
from groundstation.hil.messages import Home
from groundstation.station import GroundStation, StationConfig

SITE = Home()
FIXES = 400  # one per control step (4 ms apart): each its own time stamp, so its own draw


def _builder(source) -> TelemetryBuilder:
    return TelemetryBuilder(mavlink.MAVLink(None, 1, 1), source, SITE, SimulatedBattery())


def _packed(msg) -> bytes:
    """The frame a fresh link would send (sequence number 0): equal messages, equal bytes."""
    return bytes(msg.pack(mavlink.MAVLink(None, 1, 1)))


class NoTruthSource(SimulatedSource):
    """An HIL-like source: nobody knows the truth, and the clock is the test's."""

    def __init__(self, vehicle: SimulatedVehicle) -> None:
        super().__init__(vehicle)
        self.clock_s = 0.0

    @property
    def truth(self) -> None:
        return None

    @property
    def time_s(self) -> float:
        return self.clock_s


@pytest.fixture(scope="module")
def on_the_ground() -> dict[str, np.ndarray]:
    """FIXES fixes of a vehicle sitting on the ground (disarmed), each with the truth at its
    time: NED position errors (m), ground speeds (m/s) and the raw messages."""
    source = SimulatedSource(SimulatedVehicle(seed=3))
    builder = _builder(source)
    errors, speeds, truth_speeds, messages = [], [], [], []
    for _ in range(FIXES):
        source.step()
        msg = builder.build("GPS_RAW_INT")
        truth = source.truth
        errors.append(np.subtract(SITE.to_ned(msg.lat, msg.lon, msg.alt), truth[X_POS:Z_POS + 1]))
        speeds.append(msg.vel * 1e-2)
        truth_speeds.append(float(np.hypot(*source.vehicle.body.ned_velocity[:2])))
        messages.append(msg)
    return {"errors": np.array(errors), "speeds": np.array(speeds),
            "truth_speeds": np.array(truth_speeds), "messages": messages}


# --- the receiver's noise --------------------------------------------------------------------
def test_position_error_is_white_noise_of_the_reported_accuracy(on_the_ground):
    err = on_the_ground["errors"]
    sigma = np.array([GNSS_H_ACC_M, GNSS_H_ACC_M, GNSS_V_ACC_M])
    std = err.std(axis=0, ddof=1)
    # the sample std's standard error is sigma / sqrt(2 (N - 1))
    assert np.all(np.abs(std / sigma - 1.0) < 4.0 / math.sqrt(2 * (FIXES - 1))), std
    assert np.all(np.abs(err.mean(axis=0)) < 4.0 * sigma / math.sqrt(FIXES)), err.mean(axis=0)
    # white: a fix's error says nothing of the next one's (lag-1 correlation ~ N(0, 1/N))
    for axis in range(3):
        e = err[:, axis] - err[:, axis].mean()
        lag1 = float(np.dot(e[:-1], e[1:]) / np.dot(e, e))
        assert abs(lag1) < 4.0 / math.sqrt(FIXES), (axis, lag1)


def test_speed_error_is_the_reported_velocity_accuracy(on_the_ground):
    """At rest the ground speed is the norm of two N(0, vel_acc^2) axes: E[speed^2] is
    2 vel_acc^2 (speed^2 / vel_acc^2 is chi-square with 2 dof, variance 4)."""
    assert np.max(on_the_ground["truth_speeds"]) < 0.01  # the vehicle does sit still
    speed2 = on_the_ground["speeds"] ** 2 / GNSS_VEL_ACC_M_S ** 2
    assert abs(speed2.mean() / 2.0 - 1.0) < 4.0 * (2.0 / 2.0) / math.sqrt(FIXES), speed2.mean()
    # a course on every fix, as PX4 sends its receiver's: "unknown" at low speed would drop
    # those fixes' velocity, and with the noise a vehicle at rest is slow most of the time
    assert all(0 <= msg.cog < 36000 for msg in on_the_ground["messages"])


def test_the_fix_reports_its_accuracies_in_mm(on_the_ground):
    for msg in on_the_ground["messages"]:
        assert (msg.h_acc, msg.v_acc, msg.vel_acc) == (
            round(GNSS_H_ACC_M * 1000), round(GNSS_V_ACC_M * 1000),
            round(GNSS_VEL_ACC_M_S * 1000))
        assert msg.fix_type == mavlink.GPS_FIX_TYPE_3D_FIX
    stamps = [m.time_usec for m in on_the_ground["messages"]]
    assert stamps == sorted(set(stamps)) and stamps[0] < 1e9  # the boot clock, in us


def test_every_link_and_every_run_sees_the_same_fix():
    def run() -> tuple[bytes, bytes, np.ndarray]:
        source = SimulatedSource(SimulatedVehicle(seed=5))
        builder = _builder(source)
        for _ in range(50):
            source.step()
        return (_packed(builder.build("GPS_RAW_INT", link=0)),
                _packed(builder.build("GPS_RAW_INT", link=1)), source.truth.copy())

    gcs, api, truth = run()
    assert gcs == api  # the two links at the same simulated time
    again_gcs, _, again_truth = run()
    assert np.array_equal(truth, again_truth) and again_gcs == gcs  # a rerun of the flight


def test_the_fix_follows_the_truth_not_the_estimate():
    source = SimulatedSource(SimulatedVehicle(seed=3))
    builder = _builder(source)
    for _ in range(10):
        source.step()
    source.controller.estimate[X_POS] = 500.0  # an estimate far off: not what a receiver sees
    msg = builder.build("GPS_RAW_INT")
    north = SITE.to_ned(msg.lat, msg.lon, msg.alt)[0]
    assert abs(north - source.truth[X_POS]) < 5 * GNSS_H_ACC_M


def test_without_a_truth_the_fix_is_the_estimate_with_the_noise():
    source = NoTruthSource(SimulatedVehicle(seed=3))
    builder = _builder(source)
    where = np.array([30.0, -20.0, -5.0])
    source.controller.estimate[X_POS:Z_POS + 1] = where
    errors = []
    for k in range(FIXES):
        source.clock_s = 1.0 + 0.1 * k
        msg = builder.build("GPS_RAW_INT")
        errors.append(np.subtract(SITE.to_ned(msg.lat, msg.lon, msg.alt), where))
    err = np.array(errors)
    sigma = np.array([GNSS_H_ACC_M, GNSS_H_ACC_M, GNSS_V_ACC_M])
    assert np.all(np.abs(err.mean(axis=0)) < 4.0 * sigma / math.sqrt(FIXES)), err.mean(axis=0)
    assert np.all(np.abs(err.std(axis=0, ddof=1) / sigma - 1.0)
                  < 4.0 / math.sqrt(2 * (FIXES - 1)))


# --- GPS_RAW_INT's time stamp at the station ---------------------------------------------
class FakeClock:
    def __init__(self, t0_s: float = 1.8e9) -> None:
        self.ns = int(t0_s * 1e9)

    def __call__(self) -> int:
        return self.ns


def _frame(mav: mavlink.MAVLink, msg) -> bytes:
    data = bytes(msg.pack(mav))
    mav.seq = (mav.seq + 1) % 256
    return data


def _gps(time_usec: int) -> mavlink.MAVLink_gps_raw_int_message:
    return mavlink.MAVLink_gps_raw_int_message(
        time_usec, mavlink.GPS_FIX_TYPE_3D_FIX, 387369000, -91395000, 100000, 50, 80, 30, 9000,
        12, 100000, 500, 800, 100, 0, 0)


def _attitude(boot_s: float) -> mavlink.MAVLink_attitude_message:
    return mavlink.MAVLink_attitude_message(round(boot_s * 1000), 0, 0, 0, 0, 0, 0)


LATENCY_S = 0.01


@pytest.fixture
def synced():
    """A station whose clock sync of vehicle 1 has heard ATTITUDE at boot 100..110 s, each
    LATENCY_S after it was stamped; ground time = boot + ``t_boot0``."""
    clock = FakeClock()
    station = GroundStation(StationConfig(), clock=clock)
    mav = mavlink.MAVLink(None, 1, 1)
    t_boot0 = clock() * 1e-9 - 100.0
    for i in range(51):
        boot = 100.0 + 0.2 * i
        clock.ns = int((t_boot0 + boot + LATENCY_S) * 1e9)
        station.ingest(_frame(mav, _attitude(boot)), clock())
    return station, clock, mav, t_boot0


def test_a_boot_stamp_is_mapped_by_the_clock_sync_without_feeding_it(synced):
    station, clock, mav, t_boot0 = synced
    sync = station.vehicles[1].clock(1)
    before = (sync.offset_s, sync.samples, sync.last_boot_s)
    # a fix taken 0.3 s before its message left (a receiver's stamp is its fix's time)
    clock.ns = int((t_boot0 + 110.0 + LATENCY_S) * 1e9)
    station.ingest(_frame(mav, _gps(int(109.7e6))), clock())
    gps = station.latest(1, "gps")
    assert gps["t_boot_s"] == pytest.approx(109.7, abs=1e-6)
    assert gps["t"] == pytest.approx(t_boot0 + 109.7 + LATENCY_S, abs=1e-3)
    assert math.isnan(gps["time_utc_s"])
    # a stamp far back, near a boot clock's zero, fed to the sync would be a reboot; one
    # from the future would move the offset: neither touches it
    for boot in (2.0, 130.0):
        station.ingest(_frame(mav, _gps(int(boot * 1e6))), clock())
        assert station.latest(1, "gps")["t"] == pytest.approx(t_boot0 + boot + LATENCY_S,
                                                              abs=1e-3)
    assert (sync.offset_s, sync.samples, sync.last_boot_s) == before
    assert station.vehicles[1].reboots == 0
    assert not [e for e in station.events if e.kind == "vehicle_rebooted"]


def test_a_unix_stamp_has_no_boot_time_and_the_reception_time(synced):
    station, clock, mav, _ = synced
    sync = station.vehicles[1].clock(1)
    before = (sync.offset_s, sync.samples)
    utc_us = 1_766_000_000_000_000  # December 2025
    clock.ns += 5_000_000
    station.ingest(_frame(mav, _gps(utc_us)), clock())
    gps = station.latest(1, "gps")
    assert math.isnan(gps["t_boot_s"])
    assert gps["t"] == pytest.approx(clock() * 1e-9, abs=1e-6)
    assert gps["time_utc_s"] == pytest.approx(utc_us * 1e-6)
    assert (sync.offset_s, sync.samples) == before
    assert station.vehicles[1].reboots == 0


def test_a_boot_stamp_before_any_sync_gets_the_reception_time():
    clock = FakeClock()
    station = GroundStation(StationConfig(), clock=clock)
    mav = mavlink.MAVLink(None, 1, 1)
    station.ingest(_frame(mav, _gps(int(12.5e6))), clock())
    gps = station.latest(1, "gps")
    assert gps["t_boot_s"] == pytest.approx(12.5)
    assert gps["t"] == pytest.approx(clock() * 1e-9)
    assert not station.vehicles[1].clock(1).synced


def test_the_simulated_fix_reaches_the_station_with_its_accuracies():
    source = SimulatedSource(SimulatedVehicle(seed=3))
    builder = _builder(source)
    for _ in range(25):
        source.step()
    clock = FakeClock()
    station = GroundStation(StationConfig(), clock=clock)
    station.ingest(_frame(mavlink.MAVLink(None, 1, 1), builder.build("GPS_RAW_INT")), clock())
    gps = station.latest(1, "gps")
    assert gps["t_boot_s"] == pytest.approx(source.time_s, abs=1e-6)
    assert (gps["eph_m"], gps["epv_m"], gps["speed_accuracy_m_s"]) == pytest.approx(
        (GNSS_H_ACC_M, GNSS_V_ACC_M, GNSS_VEL_ACC_M_S))


# --- the vehicle's sensors as EKF2 parameters ----------------------------------------------
def test_a_noisier_vehicle_states_its_larger_sensor_noise():
    quiet = SimulatedVehicle(seed=1)
    noisy_sensors = SensorConfig(gyro_noise_rad_s=0.02, baro_noise_pa=6.0,
                                 accel_noise_m_s2=0.4)
    noisy = SimulatedVehicle(sensors=noisy_sensors, seed=1)
    q, n = quiet.controller.params, noisy.controller.params
    # per step of EKF2's 10 ms (EKF2_PREDICT_US) from a 250 Hz IMU's noise per sample
    per_period = (1.0 / noisy_sensors.imu_rate_hz / (n["EKF2_PREDICT_US"] * 1e-6)) ** 0.5
    assert per_period == pytest.approx(0.4 ** 0.5)
    assert n["EKF2_GYR_NOISE"] == pytest.approx(0.02 * per_period)
    assert n["EKF2_ACC_NOISE"] == pytest.approx(0.4 * per_period)
    assert q["EKF2_GYR_NOISE"] < n["EKF2_GYR_NOISE"] and q["EKF2_ACC_NOISE"] < n["EKF2_ACC_NOISE"]
    assert n["EKF2_BARO_NOISE"] == pytest.approx(3.0 * q["EKF2_BARO_NOISE"])
    assert n["EKF2_BARO_NOISE"] == pytest.approx(noisy_sensors.baro_noise_m)
    # the default vehicle's values are the parameters' defaults
    for name, value in sensor_noise_params(SensorConfig()).items():
        assert q[name] == pytest.approx(value) == pytest.approx(PARAM_SPECS[name].default)


def test_the_callers_params_win_over_the_vehicles_sensors():
    noisy = SensorConfig(gyro_noise_rad_s=0.02, baro_noise_pa=6.0)
    vehicle = SimulatedVehicle(sensors=noisy, seed=1,
                               params={"EKF2_GYR_NOISE": 0.007, "MPC_LAND_SPEED": 0.5})
    p = vehicle.controller.params
    assert p["EKF2_GYR_NOISE"] == pytest.approx(0.007)  # named: the caller's
    assert p["EKF2_BARO_NOISE"] == pytest.approx(noisy.baro_noise_m)  # not named: the sensors'
    assert p["MPC_LAND_SPEED"] == pytest.approx(0.5)


def test_the_stated_noise_can_be_set_back():
    vehicle = SimulatedVehicle(sensors=SensorConfig(baro_noise_pa=150.0), seed=1)
    value = vehicle.controller.params["EKF2_BARO_NOISE"]
    assert vehicle.controller.set_param("EKF2_BARO_NOISE", value) == pytest.approx(value)
