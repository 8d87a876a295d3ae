"""The browser view: a viser app showing the ALIV3 live (``aliv monitor``, ``aliv demo``) or
replayed from a log (``aliv replay``).

Modules, from the bottom up:

* :mod:`web.frames`: the one fixed NED/FRD -> viser conversion (x north, y west, z up);
* :mod:`web.geometry`: node poses from a sample (body, tilted rotors, thrust arrows);
* :mod:`web.sources`: the live station's buffers or a replayed ``Flight``, read alike;
* :mod:`web.scene`, :mod:`web.plots`, :mod:`web.live_panel`, :mod:`web.replay_controls`:
  the 3D scene, the uPlot charts, the status panel, the replay's controls;
* :mod:`web.field_picker`, :mod:`web.flight_path`, :mod:`web.pilot`: a plot of any field,
  the path from above, the battery, GPS and altitude as text;
* :mod:`web.playback`: the replay's clock (pure);
* :mod:`web.server`: starting viser on 127.0.0.1, the URL, the browser;
* :mod:`web.view`: :class:`~web.view.LiveView` and :class:`~web.view.ReplayView`;
* :mod:`web.headless`: headless Chromium for the tests and the benchmark.

The view is read-only: it is never given the link, and sends nothing to a vehicle.
"""
