"""Fixtures and rules every test module shares (plain helpers: :mod:`tests.helpers`).

Markers (registered in pyproject.toml):

* ``realtime``: runs processes or threads against the wall clock (the simulated vehicle
  paced in real time, the monitor, ``aliv demo``, HIL pairs, MAVSDK). Set per module or per
  test.
* ``browser``: drives headless Chromium. Given to every test that asks for the ``browser``
  fixture (tests/web). Skipped when /usr/bin/chromium is absent, unless ALIV_REQUIRE_BROWSER
  is set (``.ci/run``): then it fails.
* ``reallogs``: reads ../shared/flights. Given to every test that asks for the ``flights``
  fixture, or marked by hand where a module's helper opens the logs. Skipped only when that
  folder is absent.
* ``px4``: starts a real PX4 SITL from ../shared/px4-sitl (:mod:`tests.px4_sitl`). Skipped
  when that folder is absent, unless ALIV_REQUIRE_PX4 is set (``.ci/run``): then it fails.

``pytest -m "not realtime and not browser"`` is the quick loop; plain ``pytest`` runs all.
Nothing is skipped for a reason inside the project: a missing module of ours is an error.
"""

from __future__ import annotations

import threading
from pathlib import Path

import pytest

from tests import helpers, px4_sitl


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    """Markers by fixture use: whoever asks for ``browser`` or ``flights`` is marked so."""
    for item in items:
        names = getattr(item, "fixturenames", ())
        if "browser" in names:
            item.add_marker(pytest.mark.browser)
        if "flights" in names:
            item.add_marker(pytest.mark.reallogs)


@pytest.hookimpl(tryfirst=True)  # before the fixtures are set up
def pytest_runtest_setup(item: pytest.Item) -> None:
    """The one skip rule for each resource outside the project."""
    reads_logs = item.get_closest_marker("reallogs") is not None
    helpers.current_test_reads_logs = reads_logs
    if reads_logs:
        reason = helpers.flights_missing()
        if reason:
            pytest.skip(reason)
    if item.get_closest_marker("px4") is not None:
        _skip_unless_required(px4_sitl.px4_missing(), px4_sitl.px4_required(),
                              "ALIV_REQUIRE_PX4")
    if item.get_closest_marker("browser") is not None:
        _skip_unless_required(helpers.chromium_missing(), helpers.browser_required(),
                              "ALIV_REQUIRE_BROWSER")


def _skip_unless_required(reason: str | None, required: bool, variable: str) -> None:
    """Skip for a missing resource, or fail where ``variable`` says it must be there (CI)."""
    if reason and required:
        pytest.fail(f"{variable} is set but {reason}", pytrace=False)
    if reason:
        pytest.skip(reason)

def pytest_runtest_teardown(item: pytest.Item) -> None:
    helpers.current_test_reads_logs = False


@pytest.fixture
def flights() -> Path:
    """The real flight logs' folder (the test is marked ``reallogs``: skipped without it)."""
    return helpers.FLIGHTS


@pytest.fixture
def no_threads_left():
    """Fails a test that leaves a thread running (a station, a vehicle, a socket reader):
    ask for it, or ``pytestmark = pytest.mark.usefixtures("no_threads_left")``."""
    before = set(threading.enumerate())
    yield
    left = set(threading.enumerate()) - before
    assert not left, f"threads left running: {sorted(t.name for t in left)}"
