"""Our MCAP layout for converted logs (``aliv convert``), beside the recorder's own topics.

A converted file is a recording (:mod:`flightdata.recording.writer`: metadata ``aliv``,
``/tf`` and ``/pose`` for Foxglove's 3D panel, ``/mavlink/raw`` for a tlog's frames) plus:

* ``/flight/<topic>``: one JSON message per row of a flight-schema topic, its columns as
  fields (NaN as null), with a jsonschema made from :mod:`flightdata.schema` (units in the
  descriptions); log time = the row's ``t``;
* ``/log/messages``: the log's messages, ``{"t", "level", "text"}``;
* Foxglove's map, log panel, vehicle model and the parameters
  (:mod:`flightdata.recording.foxglove`: ``/location/gps``, ``/location``,
  ``/location/home``, ``/location/truth``, ``/log``, ``/vehicle/model``, ``/parameters``,
  ``/parameters/set``), written but not read back: the flight is in the channels above;
* in the ``aliv`` metadata: ``converted_from``, ``source_format``, ``time_base`` and, as JSON
  text, ``vehicle``, ``parameters``, ``parameter_changes``, ``warnings``, ``sources``.

Reading it back (:mod:`replay.formats.mcap`) gives the same flight: topics, columns, counts.
"""

from __future__ import annotations

from typing import Any

from flightdata.schema import TOPICS_BY_NAME

FLIGHT_TOPIC_PREFIX = "/flight/"
LOG_MESSAGES_TOPIC = "/log/messages"
LOG_MESSAGE_SCHEMA_NAME = "aliv.LogMessage"
TLOG_LINK = "tlog"  # the raw channel's link name for a tlog's frames

#: Metadata keys (in the recorder's ``aliv`` record) holding JSON text.
JSON_METADATA = ("vehicle", "parameters", "parameter_changes", "warnings", "sources")

LOG_MESSAGE_SCHEMA: dict[str, Any] = {
    "$schema": "https://json-schema.org/draft/2020-12/schema",
    "title": LOG_MESSAGE_SCHEMA_NAME,
    "description": "A message the vehicle logged (ULog logging, STATUSTEXT) or an event",
    "type": "object",
    "properties": {
        "t": {"type": "number", "description": "time, s (the flight's time base)"},
        "level": {"type": "string", "description": "EMERGENCY ... DEBUG, or EVENT"},
        "text": {"type": "string"},
    },
    "required": ["t", "level", "text"],
}


def flight_topic_schema(name: str) -> dict[str, Any]:
    """The jsonschema of ``/flight/<name>`` messages."""
    tp = TOPICS_BY_NAME[name]
    properties: dict[str, Any] = {}
    for col in tp.all_columns:
        if col.is_text:
            properties[col.name] = {"type": "string", "description": col.description}
        else:
            unit = f" [{col.unit}]" if col.unit else ""
            properties[col.name] = {"type": "number",
                                    "description": f"{col.description}{unit}; null when NaN"}
    return {
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "title": f"aliv.flight.{name}",
        "description": f"flight schema topic {name}: {tp.description}",
        "type": "object",
        "properties": properties,
        "required": list(tp.all_column_names),
    }
