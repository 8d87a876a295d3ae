"""The ground estimate in batches (issue 27): the rows are those of stepping every estimator on
every sample as it comes (:mod:`tests.groundstation.per_sample_ground_estimate`, the code as
it was), through the velocity aiding, the barometer's sources, bad samples and a reboot; a
batch waits at most ``batch_s`` of vehicle time, and the station steps what waits on a quiet
link."""

from __future__ import annotations

import math
from collections import defaultdict

import numpy as np
import pytest

from analysis.model.airframe import GRAVITY_M_S2
from flightdata.mavlink.dialect import mavlink
from groundstation.ground_estimate import GroundEstimate, GroundEstimateConfig
from tests.groundstation.per_sample_ground_estimate import PerSampleGroundEstimate
from tests.helpers import FakeClock, encoder, frame, heartbeat, offline_station

DT = 0.004  # 250 Hz
FIELD_NED = 0.5 * np.array([math.cos(math.radians(60)), 0.0, math.sin(math.radians(60))])


def _body(phi: float, theta: float, psi: float, v_ned: np.ndarray) -> np.ndarray:
    """S^T v: an NED vector in body axes (ZYX Euler angles)."""
    cf, sf, ct, st, cp, sp = (math.cos(phi), math.sin(phi), math.cos(theta), math.sin(theta),
                              math.cos(psi), math.sin(psi))
    S = np.array([[cp * ct, cp * st * sf - sp * cf, cp * st * cf + sp * sf],
                  [sp * ct, sp * st * sf + cp * cf, sp * st * cf - cp * sf],
                  [-st, ct * sf, ct * cf]])
    return S.T @ v_ned


def sensor_stream(seconds: float = 12.0, seed: int = 1) -> list[tuple]:
    """What the station's hooks pass on, in order: ("imu", message, t_ground, t_boot),
    ("velocity", t_boot, v_ned), ("pressure", pa, t_ground), ("reboot",). A vehicle still for
    a second, then rocking and flying an x-step (the velocity aiding's case); among it a
    NaN accelerometer sample, a NaN magnetometer reading, a repeated time stamp, a velocity
    out of order and a NaN one, a gap in the velocities (stale: unaided), SCALED_PRESSURE
    stopping (HIGHRES_IMU's own barometer after 2 s), and a reboot."""
    rng = np.random.default_rng(seed)
    out: list[tuple] = []
    n = int(round(seconds / DT))
    reboot_at = n * 2 // 3
    boot0 = 40.0
    for k in range(n):
        if k == reboot_at:
            out.append(("reboot",))
            boot0 = -k * DT + 3.0  # the vehicle's clock starts again near 3 s
        t = k * DT
        tg = 1000.0 + t
        tb = boot0 + t
        if k == 700:
            tb -= DT  # a repeated time stamp: no predict over it
        s = max(0.0, t - 1.0)
        phi, theta, psi = 0.2 * math.sin(1.5 * s), 0.15 * math.sin(1.1 * s), 0.05 * s
        dphi = 0.3 * math.cos(1.5 * s) if t > 1 else 0.0
        dtheta = 0.165 * math.cos(1.1 * s) if t > 1 else 0.0
        dpsi = 0.05 if t > 1 else 0.0
        gyro = np.array([dphi - math.sin(theta) * dpsi,
                         math.cos(phi) * dtheta + math.sin(phi) * math.cos(theta) * dpsi,
                         -math.sin(phi) * dtheta + math.cos(phi) * math.cos(theta) * dpsi])
        # an x-step: x = 2 (1 - cos(w s)) / 2 over 3 s, then held
        w = math.pi / 3.0
        moving = 2.0 < t < 5.0
        a_ned = np.array([2.0 * w * w * math.cos(w * (t - 2.0)) / 2 if moving else 0.0, 0, 0])
        v_ned = np.array([2.0 * w * math.sin(w * (t - 2.0)) / 2 if moving else 0.0, 0.1, 0])
        accel = _body(phi, theta, psi, a_ned - [0.0, 0.0, GRAVITY_M_S2]) + 0.05 * \
            rng.standard_normal(3)
        mag = _body(phi, theta, psi, FIELD_NED) + 0.002 * rng.standard_normal(3)
        gyro = gyro + 0.002 * rng.standard_normal(3)
        fields = 0x3F | 0x1000 | (0x1C0 if k % 5 == 0 else 0) | (0x200 if k % 10 == 0 else 0)
        if k == 400:
            accel[1] = math.nan  # skipped
        if k == 405:
            mag[2] = math.nan  # not an update
        out.append(("imu", mavlink.MAVLink_highres_imu_message(
            int(tb * 1e6), *accel, *gyro, *mag, 1013.25 + 0.02 * rng.standard_normal(), 0.0,
            0.0, 25.0, fields, 0), tg, tb))
        if k % 8 == 3 and not 1500 < k < 1600:  # 31 Hz, with a 0.4 s gap (stale)
            out.append(("velocity", tb - 0.002, tuple(v_ned + 0.01 * rng.standard_normal(3))))
            if k == 899:
                out.append(("velocity", tb - 0.05, (9.0, 9.0, 9.0)))  # older: ignored
                out.append(("velocity", tb + 0.001, (math.nan, 0.0, 0.0)))
        if k % 12 == 6 and k < n // 2:  # 21 Hz, then no more SCALED_PRESSURE
            out.append(("pressure", 101325.0 + 3.0 * rng.standard_normal(), tg))
    return out


def _feed(estimate: GroundEstimate | PerSampleGroundEstimate, stream: list[tuple],
          flush_every_s: float | None = None) -> dict[str, list[tuple]]:
    """The stream through the station's calls; the rows per topic, in order. A batched
    estimate is flushed before a reboot's restart, every ``flush_every_s`` of ground time
    (the station's poll) and at the end, as the station does."""
    flush = getattr(estimate, "flush", lambda: [])
    rows: dict[str, list[tuple]] = defaultdict(list)
    last_flush = -math.inf

    def take(new: list) -> None:
        for topic, block in new:  # a block of rows (batched), or one row (per sample)
            rows[topic].extend(map(tuple, np.atleast_2d(block).tolist()))

    for item in stream:
        kind = item[0]
        if kind == "imu":
            _, msg, tg, tb = item
            take(estimate.imu(msg, tg, tb))
            if flush_every_s is not None and tg - last_flush >= flush_every_s:
                last_flush = tg
                take(flush())
        elif kind == "velocity":
            estimate.velocity(item[1], item[2])
        elif kind == "pressure":
            estimate.pressure(item[1], item[2])
        else:
            take(flush())
            estimate.reset()
    take(flush())
    return rows


@pytest.fixture(scope="module")
def stream() -> list[tuple]:
    return sensor_stream()


@pytest.fixture(scope="module")
def reference(stream) -> tuple[dict[str, list[tuple]], PerSampleGroundEstimate]:
    old = PerSampleGroundEstimate(1, GroundEstimateConfig())
    return _feed(old, stream), old


@pytest.mark.parametrize(("batch_s", "flush_every_s"),
                         [(0.02, 0.05), (0.0, None), (0.02, None), (0.5, 0.13), (5.0, None)])
def test_the_batches_give_the_rows_of_stepping_each_sample(stream, reference, batch_s,
                                                           flush_every_s):
    """Batches of 20 ms flushed at each poll; one sample at a time; batches only; batches
    longer than the polls; batches that fill the staging array (256 samples) first."""
    expected, old = reference
    new = GroundEstimate(1, GroundEstimateConfig(batch_s=batch_s))
    rows = _feed(new, stream, flush_every_s)
    assert set(rows) == set(expected) == {"ground_estimate_seed", "ground_estimate_full"}
    for topic, want in expected.items():
        got = np.array(rows[topic])
        assert got.shape == np.array(want).shape, topic
        # the times exactly; the estimates to rounding (the slope's sums are another order)
        np.testing.assert_array_equal(got[:, :3], np.array(want)[:, :3])
        np.testing.assert_allclose(got, np.array(want), rtol=0, atol=1e-9, err_msg=topic)
    assert (new.skipped, new.samples, new.aided_samples, new.ready) == (
        old.skipped, old.samples, old.aided_samples, old.ready)
    for kind, est in new.estimators.items():  # what the live blocks publish, as each step's
        was = old.estimators[kind]
        for name in ("attitude", "gyro_bias", "altitude"):
            np.testing.assert_allclose(getattr(est, name), getattr(was, name), rtol=0,
                                       atol=1e-9, err_msg=f"{kind} {name}")
    assert new.skipped == 1 and new.aided_samples > 200  # the stream's cases were there


def test_the_stream_exercises_what_it_says(reference):
    """The reference's own counts: the reboot restarted it, the aiding ran (and stopped in the
    gap), and both kinds published."""
    rows, old = reference
    full = np.array(rows["ground_estimate_full"])
    boot = full[:, 1]
    assert np.sum(np.diff(boot) < -1.0) == 1  # one reboot: the clock starts again
    assert 0 < old.aided_samples < old.samples  # aided after the reboot, not in the gap


def test_a_batch_waits_at_most_batch_s_of_vehicle_time():
    est = GroundEstimate(1, GroundEstimateConfig(init_samples=5, batch_s=0.02))
    stepped = []
    for k in range(60):
        m = mavlink.MAVLink_highres_imu_message(k * 4000, 0.0, 0.0, -9.81, 0.0, 0.0, 0.0, 0.2,
                                                0.0, 0.4, 1013.25, 0.0, 0.0, 25.0, 0x1FFF, 0)
        rows = est.imu(m, 100.0 + k * DT, k * DT)
        stepped += [t_boot for topic, block in rows if topic == "ground_estimate_full"
                    for t_boot in block[:, 1]]
        if k >= 5:  # initialised: each sample stepped has a row
            oldest_waiting = stepped[-1] + DT if stepped else 0.0
            assert k * DT - oldest_waiting < 0.02, k  # (a sample already stepped: < 0)
    assert est.flush() and not est.flush()  # what waited; then nothing
    assert est.samples == 60 and est.ready


def test_the_window_keeps_the_least_squares_slope_as_velocities_come_and_go():
    rng = np.random.default_rng(3)
    window = VelocityWindow(rebase_s=1.2)
    t = 5000.0  # a long flight's boot time
    for k in range(20000):  # 30 Hz for 11 minutes, a 0.3 s window
        t += rng.uniform(0.02, 0.045)
        window.append((t, *(rng.normal(0.0, 3.0, 3) + 10.0 + 0.5 * k).tolist()))
        window.drop_older(t - 0.3)
        if k > 0 and k % 997 == 0 or k == 19999:
            times = np.array([s[0] for s in window.samples])
            v = np.array([s[1:] for s in window.samples])
            want = np.polyfit(times - times[0], v, 1)[0]
            np.testing.assert_allclose(window.slope(), want, rtol=1e-9, atol=1e-9)
    still = VelocityWindow()
    for _ in range(3):
        still.append((1.0, 0.0, 0.0, 0.0))
    assert still.slope() is None  # no spread in time
    assert VelocityWindow().slope() is None


def test_the_station_steps_what_waits_at_its_poll_and_its_close():
    clock = FakeClock()
    station, _ = offline_station(clock, ground_estimate=GroundEstimateConfig(init_samples=10))
    mav = encoder()
    station.ingest(frame(mav, heartbeat()), clock())
    for i in range(62):
        clock.advance(DT)
        station.ingest(frame(mav, mavlink.MAVLink_highres_imu_message(
            4000 * (i + 1), 0.0, 0.0, -9.81, 0.0, 0.0, 0.0, 0.2, 0.0, 0.4, 1013.25, 0.0, 0.0,
            20.0, 0x1FFF, 0)), clock())
    buffer = station.buffer(1, "ground_estimate_full")
    assert buffer is not None and buffer.total < 62 - 10 + 1  # the last batch waits
    station.periodic(clock() * 1e-9)  # the poll's periodic work: a quiet link
    assert buffer.total == 62 - 10 + 1  # the sample that initialised, and each after it
    assert station.latest(1, "ground_estimate_full")["t_boot_s"] == pytest.approx(62 * DT)
    station.ingest(frame(mav, mavlink.MAVLink_highres_imu_message(
        4000 * 63, 0.0, 0.0, -9.81, 0.0, 0.0, 0.0, 0.2, 0.0, 0.4, 1013.25, 0.0, 0.0, 20.0,
        0x1FFF, 0)), clock())
    station.close()
    assert buffer.total == 62 - 10 + 2


@pytest.mark.parametrize("fields_updated", [0x003F | 0x0E00, 0x1FFF])
def test_a_vehicle_without_a_magnetometer_gets_roll_and_pitch_not_a_traceback(fields_updated):
    """HIGHRES_IMU with a zero field (no magnetometer fitted: with or without its bits in
    fields_updated): both filters start north and fuse the accelerometer only, and the
    station goes on (a zero field used to divide by zero in the seed filter's kernel)."""
    station, _ = offline_station(FakeClock())
    mav = encoder()
    roll = 0.2  # tilted: the accelerometer alone says so
    for i in range(500):
        station.ingest(frame(mav, mavlink.MAVLink_highres_imu_message(
            4000 * i + 1, 0.0, -GRAVITY_M_S2 * math.sin(roll), -GRAVITY_M_S2 * math.cos(roll),
            0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1013.25, 0.0, 0.0, 20.0, fields_updated, 0)),
            10**18 + 4_000_000 * i)
    station.periodic(2e9)
    for kind in ("seed", "full"):
        row = station.latest(1, f"ground_estimate_{kind}")
        assert row["roll"] == pytest.approx(roll, abs=0.01), kind
        assert row["pitch"] == pytest.approx(0.0, abs=0.01) and row["yaw"] == 0.0, kind
    assert not station.vehicles[1].telemetry.invalid_values
