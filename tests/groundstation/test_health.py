"""Loss from MAVLink sequence numbers when frames come late, twice, or not at all (issue 14):
with nothing lost, 10 % adjacent reordering read as 16.3 % loss and 100-300 ms of jitter as
94.7 %; a burst of 128 or more lost frames was read as one late frame."""

from __future__ import annotations

import numpy as np
import pytest

from flightdata.health import ComponentHealth

RATE_HZ = 250.0


def feed(order: np.ndarray, times: np.ndarray | None = None) -> ComponentHealth:
    """A component's frames, sent numbered 0, 1, 2... and received in ``order``."""
    h = ComponentHealth(1, 1, 0.0)
    times = np.arange(len(order)) / RATE_HZ if times is None else times
    for k, t in zip(order, times, strict=True):
        h.sequence(int(k) & 0xFF, float(t))
        h.last_t = float(t)
    return h


def test_a_clean_link_loses_nothing():
    h = feed(np.arange(5000))
    assert (h.lost, h.received, h.out_of_order, h.duplicates) == (0, 5000, 0, 0)


def test_adjacent_reordering_is_lateness_not_loss():
    order = np.arange(5000)
    rng = np.random.default_rng(1)
    for i in rng.choice(np.arange(0, 4998, 2), size=250, replace=False):  # 10 % of frames
        order[i], order[i + 1] = order[i + 1], order[i]
    h = feed(order)
    assert h.lost == 0 and h.received == 5000 and h.out_of_order == 250


def test_jitter_of_a_hundred_milliseconds_and_more_is_no_loss():
    rng = np.random.default_rng(2)
    sent = np.arange(5000) / RATE_HZ
    arrival = sent + rng.uniform(0.1, 0.3, size=sent.size)  # 25 to 75 frames of jitter
    order = np.argsort(arrival, kind="stable")
    h = feed(order, np.sort(arrival))
    assert h.lost == 0 and h.received == 5000 and h.out_of_order > 1000


def test_true_loss_is_counted_and_late_repeats_are_duplicates():
    rng = np.random.default_rng(3)
    kept = np.flatnonzero(rng.random(5000) >= 0.1)
    h = feed(kept)
    assert h.loss_pct == pytest.approx(100.0 * (5000 - kept.size) / 5000, abs=0.05)
    h.sequence(int(kept[-3]) & 0xFF, h.last_t)  # one sent twice
    assert h.duplicates == 1 and h.received == kept.size


@pytest.mark.parametrize("burst", [130, 200, 300, 700])
def test_a_burst_of_128_lost_frames_or_more_is_read_from_the_silence(burst):
    order = np.concatenate([np.arange(1000), np.arange(1000 + burst, 3000)])
    h = feed(order, order / RATE_HZ)
    assert h.lost == burst and h.out_of_order == 0


def test_the_tally_of_unknown_message_ids_stays_bounded():
    """A junk flood invented 2,158 message ids in one summary: the first 64 are tallied one
    by one, frames of any further id are only counted."""
    from flightdata.health import MAX_UNKNOWN_IDS, LinkCounters

    c = LinkCounters()
    for msg_id in range(2000, 4158):
        c.unknown_id(msg_id)
    c.unknown_id(2000)  # an id already tallied keeps its own count
    assert len(c.unknown_ids) == MAX_UNKNOWN_IDS and c.unknown_ids[2000] == 2
    assert c.unknown_ids_other == 2158 - MAX_UNKNOWN_IDS
    d = c.as_dict()
    assert sum(d["unknown_ids"].values()) + d["unknown_ids_other"] == 2159
