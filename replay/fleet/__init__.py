"""Many flights at once: ``aliv batch`` on Dask distributed and the flight catalogue.

* :mod:`replay.fleet.tasks`: the per-log work (``info``, ``estimate``, ``tune``, ``identify``,
  ``vibration``), the same functions the single-log commands call, run on a worker; a row per
  log and task with the task's JSON figures flattened into typed columns.
* :mod:`replay.fleet.discover`: log files from globs and folders.
* :mod:`replay.fleet.catalogue`: the Parquet table (pyarrow) and its DuckDB queries.
* :mod:`replay.fleet.batch`: the batch on a LocalCluster or an existing scheduler, resumable.
* :mod:`replay.fleet.report`: the fleet's self-contained HTML page.
* :mod:`replay.fleet.across`: one Q/R tuned over several flights, judged on held-back flights.

Only file paths and small JSON-able rows cross the wire: workers read the logs themselves.
"""
