"""The ground estimate in batches (issue 27): the rows are those of stepping every estimator on
every sample as it comes (:mod:`tests.groundstation.per_sample_ground_estimate`, the code as
it was), through the velocity aiding, the barometer's sources, bad samples and a reboot; a
batch waits at most ``batch_s`` of vehicle time, and the station steps what waits on a quiet
link."""

from __future__ import annotations

import math
from collections import defaultdict, deque
from dataclasses import replace
from types import SimpleNamespace

import numpy as np
import pytest

from analysis.estimators import live_staging as staging
from analysis.estimators import registry
from analysis.estimators.entry import LiveSettings
from analysis.model.airframe import GRAVITY_M_S2
from analysis.model.simulated_airframe import SensorReadings
from flightdata.mavlink.dialect import mavlink
from groundstation.ground_estimate import (
    EVENT_COLUMNS,
    IMU,
    PRESSURE,
    PRESSURE_PA,
    VD,
    VELOCITY,
    VN,
    GroundEstimate,
    GroundEstimateConfig,
)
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
    state, window = staging.new_state()
    t = 5000.0  # a long flight's boot time
    kept: deque[tuple[float, ...]] = deque(maxlen=staging.WINDOW_CAPACITY)
    slope = np.zeros(3)
    for k in range(20000):  # 30 Hz for 11 minutes, a 0.3 s window
        t += rng.uniform(0.02, 0.045)
        v = (rng.normal(0.0, 3.0, 3) + 10.0 + 0.5 * k).tolist()
        staging.window_append(state, window, t, *v, 1.2)
        kept.append((t, *v))
        staging.window_drop_older(state, window, t - 0.3, 1.2)
        while kept[0][0] < t - 0.3:
            kept.popleft()
        if k > 0 and k % 997 == 0 or k == 19999:
            times = np.array([s[0] for s in kept])
            want = np.polyfit(times - times[0], np.array([s[1:] for s in kept]), 1)[0]
            assert staging.window_slope(state, slope)
            np.testing.assert_allclose(slope, want, rtol=1e-9, atol=1e-9)
    full, full_window = staging.new_state()  # more velocities than the ring holds
    for k in range(600):
        staging.window_append(full, full_window, 0.01 * k, 0.5 * k, 0.0, -0.25 * k, 1e9)
    assert staging.window_slope(full, slope)
    np.testing.assert_allclose(slope, [50.0, 0.0, -25.0], rtol=1e-9)
    still, still_window = staging.new_state()
    for _ in range(3):
        staging.window_append(still, still_window, 1.0, 0.0, 0.0, 0.0, 1.0)
    assert not staging.window_slope(still, slope)  # no spread in time
    assert not staging.window_slope(staging.new_state()[0], slope)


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


# --- blocks of events (take_block), as the station hands a poll's backlog -------------------
def event_stream(seed: int, seconds: float = 4.0) -> list[tuple]:
    """Random events as the station decodes them, in arrival order: ("imu", t_ground, t_boot,
    values), ("pressure", t_ground, pa), ("velocity", t_boot, (vn, ve, vd)), ("reboot",).
    IMU samples with and without the magnetometer's and abs_pressure's bits (or none: 0),
    NaN and infinite values, repeated times; SCALED_PRESSURE on, off (stale after 2 s of
    ground time) and on again, with bad readings; velocities with a gap, repeats, older
    ones and NaN; a vehicle clock that jumps on and back, a ground clock that jumps; one
    reboot."""
    rng = np.random.default_rng(seed)
    n = int(round(seconds / DT))
    tg, tb = 5000.0, 100.0 + rng.uniform(0.0, 1000.0)
    out: list[tuple] = []
    for k in range(n):
        if k == n * 3 // 4:
            out.append(("reboot",))
            tb = 0.5
        tg += DT + rng.normal(0.0, 3e-4)
        tb += DT if rng.random() > 0.01 else 0.0  # a repeated time now and then
        if k == n // 3:
            tb += 7.0  # the vehicle's clock jumps on (the velocities stale) ...
            tg += 2.5  # ... and a pause on the ground (SCALED_PRESSURE stale)
        if k == n // 2:
            tb -= 2.0  # ... and back
        s = 0.001 * k
        accel = [0.3 * math.sin(3 * s), -0.2 * math.cos(2 * s), -GRAVITY_M_S2] + \
            0.05 * rng.standard_normal(3)
        gyro = [0.1 * math.cos(3 * s), 0.05, -0.02] + 0.002 * rng.standard_normal(3)
        mag = [0.2, 0.01 * math.sin(s), 0.43] + 0.002 * rng.standard_normal(3)
        fields = 0x3F | 0x1000 | (0x1C0 if rng.random() < 0.2 else 0) | (
            0x200 if rng.random() < 0.15 else 0)
        if rng.random() < 0.02:
            fields = 0  # an old sender: everything new
        r = rng.random()
        if r < 0.01:
            accel[rng.integers(3)] = math.nan
        elif r < 0.015:
            gyro[rng.integers(3)] = math.inf
        if rng.random() < 0.03:
            mag[rng.integers(3)] = math.nan
        abs_p = 1013.25 + 0.02 * rng.standard_normal()
        if rng.random() < 0.02:
            abs_p = math.nan if rng.random() < 0.5 else -1.0
        out.append(("imu", tg, tb, (*accel, *gyro, *mag, abs_p, 25.0 + s, fields)))
        if k % 12 == 6 and not n // 5 < k < n * 2 // 5:  # 21 Hz, off for a while
            pa = 101325.0 + 3.0 * rng.standard_normal()
            if rng.random() < 0.05:
                pa = math.nan if rng.random() < 0.5 else 0.0
            out.append(("pressure", tg, pa))
        if k % 8 == 3 and not n * 3 // 5 < k < n * 2 // 3:  # 31 Hz, with a gap
            v = (0.5 * math.sin(2 * s), 0.2 * s, -0.1) + 0.01 * rng.standard_normal(3)
            out.append(("velocity", tb - 0.002, tuple(v)))
            r = rng.random()
            if r < 0.05:
                out.append(("velocity", tb - 0.002, (9.0, 9.0, 9.0)))  # repeated: ignored
            elif r < 0.1:
                out.append(("velocity", tb - 0.05, (9.0, 9.0, 9.0)))  # older: ignored
            elif r < 0.15:
                out.append(("velocity", tb - 0.001, (math.nan, 0.0, 0.0)))
    return out


def _message(values: tuple) -> SimpleNamespace:
    """An IMU event as the message the per-message calls take."""
    names = ("xacc", "yacc", "zacc", "xgyro", "ygyro", "zgyro", "xmag", "ymag", "zmag",
             "abs_pressure", "temperature")
    return SimpleNamespace(**dict(zip(names, values[:11], strict=True)),
                           fields_updated=int(values[11]))


def _take(rows: dict[str, list[tuple]], new: list) -> None:
    for topic, block in new:
        rows[topic].extend(map(tuple, np.atleast_2d(block).tolist()))


def _per_message(estimate: GroundEstimate | PerSampleGroundEstimate,
                 events: list[tuple]) -> dict[str, list[tuple]]:
    """The events through imu / pressure / velocity; flushed before a reboot and at the end."""
    flush = getattr(estimate, "flush", lambda: [])
    rows: dict[str, list[tuple]] = defaultdict(list)
    for event in events:
        if event[0] == "imu":
            _take(rows, estimate.imu(_message(event[3]), event[1], event[2]))
        elif event[0] == "pressure":
            estimate.pressure(event[2], event[1])
        elif event[0] == "velocity":
            estimate.velocity(event[1], event[2])
        else:
            _take(rows, flush())
            estimate.reset()
    _take(rows, flush())
    return rows


def _columns(events: list[tuple]) -> tuple[np.ndarray, ...]:
    """A block of events as take_block takes it."""
    n = len(events)
    kinds = np.zeros(n, dtype=np.int8)
    t_ground, t_boot, values = np.zeros(n), np.zeros(n), np.full((n, EVENT_COLUMNS), -7.0)
    for i, event in enumerate(events):
        if event[0] == "imu":
            kinds[i], t_ground[i], t_boot[i], values[i] = IMU, event[1], event[2], event[3]
        elif event[0] == "pressure":
            kinds[i], t_ground[i], values[i, PRESSURE_PA] = PRESSURE, event[1], event[2]
        else:
            kinds[i], t_boot[i], values[i, VN:VD + 1] = VELOCITY, event[1], event[2]
    return kinds, t_ground, t_boot, values


def _in_blocks(estimate: GroundEstimate, events: list[tuple], sizes: tuple[int, ...],
               seed: int, mixed: bool = False) -> dict[str, list[tuple]]:
    """The events through take_block in blocks of sizes drawn from ``sizes``, flushed after
    some blocks (a poll) and before a reboot; ``mixed``: some blocks as messages instead."""
    rng = np.random.default_rng(seed)
    rows: dict[str, list[tuple]] = defaultdict(list)
    segments: list[list[tuple]] = [[]]
    for event in events:
        if event[0] == "reboot":
            segments.append([])
        else:
            segments[-1].append(event)
    for j, segment in enumerate(segments):
        if j:
            _take(rows, estimate.flush())
            estimate.reset()
        i = 0
        while i < len(segment):
            block = segment[i:i + int(rng.choice(sizes))]
            i += len(block)
            if mixed and rng.random() < 0.3:
                for topic, more in _per_message(estimate, block[:-1]).items():
                    rows[topic].extend(more)  # (flushed after: a poll)
                block = block[-1:]
            new = estimate.take_block(*_columns(block))
            assert len({topic for topic, _ in new}) == len(new)  # one block per topic
            _take(rows, new)
            if rng.random() < 0.3:
                _take(rows, estimate.flush())
    _take(rows, estimate.flush())
    return rows


def _same_counts(a: GroundEstimate | PerSampleGroundEstimate,
                 b: GroundEstimate | PerSampleGroundEstimate) -> None:
    assert (a.skipped, a.samples, a.aided_samples, a.ready) == (
        b.skipped, b.samples, b.aided_samples, b.ready)


@pytest.mark.parametrize("seed", [11, 12])
@pytest.mark.parametrize(("sizes", "batch_s"), [
    ((1,), 0.1), ((7,), 0.02), ((64,), 0.1), ((300,), 0.1), ((300,), 5.0),
    ((1, 7, 64, 300), 0.0), ((1, 7, 64, 300), 0.1)])
def test_a_block_of_events_gives_the_rows_of_its_messages_one_by_one(seed, sizes, batch_s):
    """Random streams (:func:`event_stream`) in blocks of 1, 7, 64 or 300 events, and of
    sizes mixed, give the per-sample reference's rows and counts, and exactly those of the
    same events through imu / pressure / velocity."""
    events = event_stream(seed)
    config = GroundEstimateConfig(batch_s=batch_s)
    old = PerSampleGroundEstimate(1, config)
    expected = _per_message(old, events)
    one_by_one = GroundEstimate(1, config)
    messages = _per_message(one_by_one, events)
    blocks = GroundEstimate(1, config)
    rows = _in_blocks(blocks, events, sizes, seed)
    assert set(rows) == set(expected) == set(messages) == {
        "ground_estimate_seed", "ground_estimate_full"}
    for topic, want in expected.items():
        got = np.array(rows[topic])
        assert got.shape == np.array(want).shape, topic
        np.testing.assert_array_equal(got[:, :3], np.array(want)[:, :3])
        np.testing.assert_allclose(got, np.array(want), rtol=0, atol=1e-9, err_msg=topic)
        np.testing.assert_array_equal(got, np.array(messages[topic]), err_msg=topic)
    _same_counts(blocks, old)
    _same_counts(blocks, one_by_one)
    assert blocks.skipped > 5 and 0 < blocks.aided_samples < blocks.samples
    # what follows a block is what follows its messages: the state is the same
    tail = event_stream(seed + 100, 1.0)
    tail = [e for e in tail if e[0] != "reboot"]
    after = _per_message(blocks, tail)
    assert after == _per_message(one_by_one, tail)
    _same_counts(blocks, one_by_one)


def test_blocks_and_messages_share_one_state():
    """Blocks and messages in turn (a station that hands some events on one by one) give
    the rows of the messages alone."""
    events = event_stream(5)
    a, b = GroundEstimate(1), GroundEstimate(1)
    assert _in_blocks(a, events, (1, 7, 64), 5, mixed=True) == _per_message(b, events)
    _same_counts(a, b)


def test_an_estimator_without_a_batch_step_steps_each_sample_of_a_block():
    """An estimator stepped a sample at a time (a registered live block without
    update_batch) takes each IMU sample of a block as the sample comes."""
    seed_entry = registry.live_estimator("seed")

    class OneAtATime:
        def __init__(self, settings: LiveSettings) -> None:
            self.inner = seed_entry.live(settings)

        def reset(self) -> None:
            self.inner.reset()

        def update(self, r: SensorReadings, a_lin: np.ndarray | None = None) -> None:
            self.inner.update(r, a_lin)

        ready = property(lambda self: self.inner.ready)
        attitude = property(lambda self: self.inner.attitude)
        gyro_bias = property(lambda self: self.inner.gyro_bias)
        altitude = property(lambda self: self.inner.altitude)

    registry.register(replace(seed_entry, live=OneAtATime), replace_existing=True)
    try:
        events = event_stream(21, 2.0)
        old = PerSampleGroundEstimate(1, GroundEstimateConfig())
        expected = _per_message(old, events)
        blocks = GroundEstimate(1, GroundEstimateConfig())
        assert [topic for _, topic, _ in blocks._each] == ["ground_estimate_seed"]
        rows = _in_blocks(blocks, events, (7, 300), 21)
    finally:
        registry.register(seed_entry, replace_existing=True)
    for topic, want in expected.items():
        np.testing.assert_array_equal(np.array(rows[topic])[:, :3], np.array(want)[:, :3])
        np.testing.assert_allclose(rows[topic], want, rtol=0, atol=1e-9, err_msg=topic)
    _same_counts(blocks, old)


def test_a_block_is_checked_and_an_empty_one_is_nothing():
    est = GroundEstimate(1)
    assert est.take_block(np.zeros(0, np.int8), np.zeros(0), np.zeros(0),
                          np.zeros((0, EVENT_COLUMNS))) == []
    with pytest.raises(ValueError, match="a block of events"):
        est.take_block(np.zeros(2, np.int8), np.zeros(2), np.zeros(2), np.zeros((2, 3)))
    assert est.samples == 0
