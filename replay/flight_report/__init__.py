"""``aliv report LOG``: Flight Review's set of plots for one log, in one self-contained HTML
file (Bokeh, its JavaScript inlined: it opens offline).

The room, one concern a module: ``build`` (the sections in order, the JSON, the page
written), ``plots`` (the shared time axis, mode shading, thinned lines, :class:`Section`),
``summary`` (the flight summary), ``control`` (attitude and rate tracking, the step response
section), ``step_response`` (PID-Analyzer's Wiener deconvolution, as Flight Review's PID
analysis), ``vehicle`` (power and hover thrust, GNSS), ``estimator`` (PX4's EKF2 flags and
test ratios), ``rerun`` (aliv's estimator rerun: ``aliv estimate --report``'s section),
``spectrogram`` (the IMU's, with PX4's filter frequencies), ``parameters`` (what changed, the
messages), ``page`` (the HTML).
"""

from replay.flight_report.build import (
    FlightReport,
    ReportOptions,
    flight_report,
    write_flight_report,
)

__all__ = ["FlightReport", "ReportOptions", "flight_report", "write_flight_report"]
