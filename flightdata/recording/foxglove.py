"""Foxglove's own message types in aliv's recordings: the map, the log panel, the vehicle model
and the parameters.

Beside the recorder's ``/tf`` and ``/pose`` (:mod:`flightdata.recording.writer`), a live
recording and a converted flight get, all JSON-encoded with a jsonschema:

* ``/location/gps`` (``foxglove.LocationFix``): the GNSS receiver (GPS_RAW_INT live, the
  flight's ``gps`` topic when converting); ``/location`` the vehicle's own fused position
  (GLOBAL_POSITION_INT); ``/location/home`` its home (HOME_POSITION: the simulator's home
  too); ``/location/truth`` the simulator's truth of a converted SITL flight. Foxglove's Map
  panel draws each as a track.
* ``/log`` (``foxglove.Log``): STATUSTEXT and the log's messages, the MAVLink severity mapped
  to Foxglove's levels (:data:`MAV_SEVERITY_LEVELS`), and the ground station's events.
* ``/vehicle/model`` (``foxglove.SceneUpdate``): the ALIV3 drawn in the body frame
  ``base_link_<sysid>`` that ``/tf`` moves: its core, four arms, four rotor discs with rotors
  2 and 4 tilted by the servo angles their PWMs command (K_s (PWM - centre), (2)), and one
  thrust arrow per rotor (T = k PWM^2, along n_i of (5)). The entity's metadata gives the
  servo angles in degrees, so Foxglove's panel shows them.
* ``/parameters`` (``aliv.Parameter``): one message per parameter value as received (live) or
  per value at the start of the log and per logged change (converted);
  ``/parameters/set`` (``aliv.ParameterSet``): the whole set once the fetch is complete
  (live) or at the start of the log (converted).

The ``foxglove.*`` schemas are Foxglove's published JSON schemas (github.com/foxglove/schemas,
``schemas/jsonschema``), the same text field for field. ``foxglove.SceneUpdate`` keeps only
the primitives written here (cubes, cylinders, arrows), as the writer's ``/tf`` schema keeps
only the fields it writes: JSON Schema allows the fields left out, and Foxglove knows the
type by its name.

Everything goes through one call, ``json_message(log_time_ns, topic, schema_name, schema,
payload)``, which the recorder has (:class:`JsonSink`).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, NamedTuple, Protocol

from analysis.model.airframe import ALIV3, Airframe
from analysis.model.frames import ned_to_flu_scalar, quaternion_ned_to_flu_scalar
from analysis.model.rotors import ROTOR_POSITIONS_PER_ARM, rotor_axis
from flightdata.flight import plain_text
from flightdata.mavlink.param_values import TYPE_NAMES

if TYPE_CHECKING:  # the dialect's import registers PX4's messages: writing JSON needs none
    from flightdata.mavlink.dialect import MavlinkMessage

LOCATION_TOPIC = "/location"
GPS_LOCATION_TOPIC = "/location/gps"
HOME_LOCATION_TOPIC = "/location/home"
TRUTH_LOCATION_TOPIC = "/location/truth"
LOG_TOPIC = "/log"
VEHICLE_MODEL_TOPIC = "/vehicle/model"
PARAMETERS_TOPIC = "/parameters"
PARAMETER_SET_TOPIC = "/parameters/set"
BODY_FRAME_PREFIX = "base_link_"  # as the writer's /tf child frames

_DIALECT = "https://json-schema.org/draft/2020-12/schema"


class JsonSink(Protocol):
    """What is written to: :meth:`flightdata.recording.writer.Recorder.json_message`."""

    def json_message(self, log_time_ns: int, topic: str, schema_name: str,
                     schema: Mapping[str, Any], payload: object) -> None: ...


class VehicleSaid(Protocol):
    """What is read of a :class:`flightdata.decoder.VehicleMessage` (the vehicle's words: a
    STATUSTEXT, or one of PX4's events as text); the recording stands below the decoder."""

    @property
    def sysid(self) -> int: ...
    @property
    def compid(self) -> int: ...
    @property
    def severity(self) -> str: ...
    @property
    def text(self) -> str: ...


# --- Foxglove's published schemas -----------------------------------------------------------
def _time(description: str) -> dict[str, Any]:
    return {"type": "object", "title": "time",
            "properties": {"sec": {"type": "integer", "minimum": 0},
                           "nsec": {"type": "integer", "minimum": 0, "maximum": 999999999}},
            "description": description}


def _duration(description: str) -> dict[str, Any]:
    return {"type": "object", "title": "duration",
            "properties": {"sec": {"type": "integer"},
                           "nsec": {"type": "integer", "minimum": 0, "maximum": 999999999}},
            "description": description}


def _vector3(description: str) -> dict[str, Any]:
    return {"title": "foxglove.Vector3", "description": description, "type": "object",
            "properties": {a: {"type": "number", "description": f"{a} coordinate length"}
                           for a in "xyz"}}


def _pose(description: str) -> dict[str, Any]:
    return {"title": "foxglove.Pose", "description": description, "type": "object",
            "properties": {
                "position": _vector3("Point denoting position in 3D space"),
                "orientation": {
                    "title": "foxglove.Quaternion",
                    "description": "Quaternion denoting orientation in 3D space",
                    "type": "object",
                    "properties": {a: {"type": "number", "description": f"{a} value"}
                                   for a in "xyzw"}}}}


def _color(description: str) -> dict[str, Any]:
    names = {"r": "Red", "g": "Green", "b": "Blue", "a": "Alpha"}
    return {"title": "foxglove.Color", "description": description, "type": "object",
            "properties": {k: {"type": "number", "description": f"{v} value between 0 and 1"}
                           for k, v in names.items()}}


def _one_of(title: str, description: str, names: tuple[str, ...]) -> dict[str, Any]:
    return {"title": title, "description": description,
            "oneOf": [{"title": name, "const": i} for i, name in enumerate(names)]}


LOCATION_FIX_SCHEMA: dict[str, Any] = {
    "title": "foxglove.LocationFix",
    "description": "A navigation satellite fix for any Global Navigation Satellite System",
    "type": "object",
    "properties": {
        "frame_id": {"type": "string", "description": "Frame for the sensor. Latitude and "
                     "longitude readings are at the origin of the frame."},
        "timestamp": _time("Timestamp of the message"),
        "latitude": {"type": "number", "description": "Latitude in degrees"},
        "longitude": {"type": "number", "description": "Longitude in degrees"},
        "altitude": {"type": "number", "description": "Altitude in meters"},
        "position_covariance": {
            "type": "array", "items": {"type": "number"}, "minItems": 9, "maxItems": 9,
            "description": "Position covariance (m^2) defined relative to a tangential plane "
                           "through the reported position. The components are East, North, "
                           "and Up (ENU), in row-major order."},
        "position_covariance_type": _one_of(
            "foxglove.PositionCovarianceType",
            "If `position_covariance` is available, `position_covariance_type` must be set to "
            "indicate the type of covariance.",
            ("UNKNOWN", "APPROXIMATED", "DIAGONAL_KNOWN", "KNOWN")),
    },
}
LOG_SCHEMA: dict[str, Any] = {
    "title": "foxglove.Log",
    "description": "A log message",
    "type": "object",
    "properties": {
        "timestamp": _time("Timestamp of log message"),
        "level": _one_of("foxglove.LogLevel", "Log level",
                         ("UNKNOWN", "DEBUG", "INFO", "WARNING", "ERROR", "FATAL")),
        "message": {"type": "string", "description": "Log message"},
        "name": {"type": "string", "description": "Process or node name"},
        "file": {"type": "string", "description": "Filename"},
        "line": {"type": "integer", "minimum": 0, "description": "Line number in the file"},
    },
}
_CUBE = {
    "title": "foxglove.CubePrimitive",
    "description": "A primitive representing a cube or rectangular prism",
    "type": "object",
    "properties": {
        "pose": _pose("Position of the center of the cube and orientation of the cube"),
        "size": _vector3("Size of the cube along each axis"),
        "color": _color("Color of the cube"),
    },
}
_CYLINDER = {
    "title": "foxglove.CylinderPrimitive",
    "description": "A primitive representing a cylinder, elliptic cylinder, or truncated cone",
    "type": "object",
    "properties": {
        "pose": _pose("Position of the center of the cylinder and orientation of the cylinder. "
                      "The flat face(s) are perpendicular to the z-axis."),
        "size": _vector3("Size of the cylinder's bounding box"),
        "bottom_scale": {"type": "number", "description": "0-1, ratio of the diameter of the "
                         "cylinder's bottom face (min z) to the bottom of the bounding box"},
        "top_scale": {"type": "number", "description": "0-1, ratio of the diameter of the "
                      "cylinder's top face (max z) to the top of the bounding box"},
        "color": _color("Color of the cylinder"),
    },
}
_ARROW = {
    "title": "foxglove.ArrowPrimitive",
    "description": "A primitive representing an arrow",
    "type": "object",
    "properties": {
        "pose": _pose("Position of the arrow's tail and orientation of the arrow. Identity "
                      "orientation means the arrow points in the +x direction."),
        "shaft_length": {"type": "number", "description": "Length of the arrow shaft"},
        "shaft_diameter": {"type": "number", "description": "Diameter of the arrow shaft"},
        "head_length": {"type": "number", "description": "Length of the arrow head"},
        "head_diameter": {"type": "number", "description": "Diameter of the arrow head"},
        "color": _color("Color of the arrow"),
    },
}
SCENE_UPDATE_SCHEMA: dict[str, Any] = {
    "title": "foxglove.SceneUpdate",
    "description": "An update to the entities displayed in a 3D scene",
    "type": "object",
    "properties": {
        "deletions": {
            "type": "array",
            "items": {
                "title": "foxglove.SceneEntityDeletion",
                "description": "Command to remove previously published entities",
                "type": "object",
                "properties": {
                    "timestamp": _time("Timestamp of the deletion. Only matching entities "
                                       "earlier than this timestamp will be deleted."),
                    "type": {
                        "title": "foxglove.SceneEntityDeletionType",
                        "description": "Type of deletion action to perform",
                        "oneOf": [
                            {"title": "MATCHING_ID", "const": 0, "description": "Delete the "
                             "existing entity on the same topic that has the provided `id`"},
                            {"title": "ALL", "const": 1, "description": "Delete all existing "
                             "entities on the same topic"}]},
                    "id": {"type": "string", "description": "Identifier which must match if "
                           "`type` is `MATCHING_ID`."},
                },
            },
            "description": "Scene entities to delete",
        },
        "entities": {
            "type": "array",
            "items": {
                "title": "foxglove.SceneEntity",
                "description": "A visual element in a 3D scene. An entity may be composed of "
                               "multiple primitives which all share the same frame of "
                               "reference.",
                "type": "object",
                "properties": {
                    "timestamp": _time("Timestamp of the entity"),
                    "frame_id": {"type": "string", "description": "Frame of reference"},
                    "id": {"type": "string", "description": "Identifier for the entity. A "
                           "entity will replace any prior entity on the same topic with the "
                           "same `id`."},
                    "lifetime": _duration(
                        "Length of time (relative to `timestamp`) after which the entity "
                        "should be automatically removed. Zero value indicates the entity "
                        "should remain visible until it is replaced or deleted."),
                    "frame_locked": {"type": "boolean", "description": (
                        "Whether the entity should keep its location in the fixed frame "
                        "(false) or follow the frame specified in `frame_id` as it moves "
                        "relative to the fixed frame (true)")},
                    "metadata": {
                        "type": "array",
                        "items": {
                            "title": "foxglove.KeyValuePair",
                            "description": "A key with its associated value",
                            "type": "object",
                            "properties": {"key": {"type": "string", "description": "Key"},
                                           "value": {"type": "string",
                                                     "description": "Value"}}},
                        "description": "Additional user-provided metadata associated with "
                                       "the entity. Keys must be unique."},
                    "arrows": {"type": "array", "items": _ARROW,
                               "description": "Arrow primitives"},
                    "cubes": {"type": "array", "items": _CUBE, "description": "Cube primitives"},
                    "cylinders": {"type": "array", "items": _CYLINDER,
                                  "description": "Cylinder primitives"},
                },
            },
            "description": "Scene entities to add or replace",
        },
    },
}

# --- aliv's parameter channels --------------------------------------------------------------
PARAMETER_SCHEMA: dict[str, Any] = {
    "$schema": _DIALECT,
    "title": "aliv.Parameter",
    "description": "One parameter value: as the vehicle sent it (PARAM_VALUE, decoded), or "
                   "from a log (its value at the start or a logged change)",
    "type": "object",
    "properties": {
        "timestamp": _time("when the value was received or logged"),
        "name": {"type": "string", "description": "parameter name (PARAM_VALUE param_id)"},
        "value": {"type": "number", "description": "the value (an integer type's value is "
                  "integral); null when NaN"},
        "type": {"type": "string", "description": "MAV_PARAM_TYPE name (REAL32, INT32, ...); "
                 "empty when the log does not say"},
        "index": {"type": "integer", "description": "param_index; -1 when not known"},
        "count": {"type": "integer", "description": "param_count; -1 when not known"},
        "sysid": {"type": "integer", "minimum": 0, "maximum": 255,
                  "description": "MAVLink system id; 0 when not known"},
        "compid": {"type": "integer", "minimum": 0, "maximum": 255,
                   "description": "MAVLink component id; 0 when not known"},
        "source": {"type": "string", "description": "PARAM_VALUE, log start or log change"},
    },
    "required": ["timestamp", "name", "value", "type", "index", "count", "sysid", "compid",
                 "source"],
}
PARAMETER_SET_SCHEMA: dict[str, Any] = {
    "$schema": _DIALECT,
    "title": "aliv.ParameterSet",
    "description": "Every parameter of one vehicle: the fetched set (live) or the values at the "
                   "start of the log (converted)",
    "type": "object",
    "properties": {
        "timestamp": _time("when the set was complete, or the start of the log"),
        "sysid": {"type": "integer", "minimum": 0, "maximum": 255,
                  "description": "MAVLink system id; 0 when not known"},
        "compid": {"type": "integer", "minimum": 0, "maximum": 255,
                   "description": "MAVLink component id; 0 when not known"},
        "count": {"type": "integer", "minimum": 0, "description": "number of parameters"},
        "parameters": {
            "type": "array",
            "items": {"type": "object",
                      "properties": {"name": {"type": "string"},
                                     "value": {"type": "number",
                                               "description": "null when NaN"}},
                      "required": ["name", "value"]},
            "description": "name and value of each, sorted by name"},
    },
    "required": ["timestamp", "sysid", "compid", "count", "parameters"],
}

# --- the log levels -------------------------------------------------------------------------
UNKNOWN, DEBUG, INFO, WARNING, ERROR, FATAL = range(6)  # foxglove.LogLevel
#: MAV_SEVERITY 0..7 (EMERGENCY, ALERT, CRITICAL, ERROR, WARNING, NOTICE, INFO, DEBUG).
MAV_SEVERITY_LEVELS = (FATAL, FATAL, FATAL, ERROR, WARNING, INFO, INFO, DEBUG)
#: The level names of a Flight's messages (flightdata.flight: EMERGENCY ... DEBUG, or EVENT).
LEVEL_NAMES = {"EMERGENCY": FATAL, "ALERT": FATAL, "CRITICAL": FATAL, "ERROR": ERROR,
               "WARNING": WARNING, "NOTICE": INFO, "INFO": INFO, "DEBUG": DEBUG, "EVENT": INFO}
#: The ground station's events that warn (the rest are INFO).
WARNING_EVENTS = frozenset({"link_lost", "link_closed", "vehicle_rebooted", "bad_frame",
                            "parameters_incomplete", "recording_failed", "clock_jump"})


def level_of_severity(severity: object) -> int:
    """A MAVLink severity as Foxglove's level (UNKNOWN for anything not 0..7)."""
    try:
        index = int(severity)
    except (TypeError, ValueError, OverflowError):
        return UNKNOWN
    return MAV_SEVERITY_LEVELS[index] if 0 <= index < len(MAV_SEVERITY_LEVELS) else UNKNOWN


def level_of_name(name: str) -> int:
    return LEVEL_NAMES.get(str(name).upper(), UNKNOWN)


# --- payloads -------------------------------------------------------------------------------
def stamp(log_time_ns: int) -> dict[str, int]:
    sec, nsec = divmod(max(int(log_time_ns), 0), 1_000_000_000)
    return {"sec": sec, "nsec": nsec}


def _number(value: Any) -> float | None:
    try:
        v = float(value)
    except (TypeError, ValueError, OverflowError):
        return None
    return v if math.isfinite(v) else None


def location_fix(log_time_ns: int, frame_id: str, latitude_deg: float, longitude_deg: float,
                 altitude_m: float, horizontal_sd_m: float = math.nan,
                 vertical_sd_m: float = math.nan, approximated: bool = False
                 ) -> dict[str, Any] | None:
    """A ``foxglove.LocationFix``, or None when latitude or longitude is missing or out of
    range. Standard deviations (m) give a diagonal ENU covariance (APPROXIMATED when the
    receiver's figure is only an estimate, as PX4's eph/epv are)."""
    lat, lon, alt = _number(latitude_deg), _number(longitude_deg), _number(altitude_m)
    if lat is None or lon is None or not (-90 <= lat <= 90 and -180 <= lon <= 180):
        return None
    h, v = _number(horizontal_sd_m), _number(vertical_sd_m)
    covariance = [0.0] * 9
    kind = 0  # UNKNOWN
    if h is not None and v is not None and h > 0 and v > 0:
        covariance[0] = covariance[4] = h * h
        covariance[8] = v * v
        kind = 1 if approximated else 2  # APPROXIMATED / DIAGONAL_KNOWN
    return {"timestamp": stamp(log_time_ns), "frame_id": frame_id, "latitude": lat,
            "longitude": lon, "altitude": alt if alt is not None else 0.0,
            "position_covariance": covariance, "position_covariance_type": kind}


def log_entry(log_time_ns: int, level: int, message: str, name: str) -> dict[str, Any]:
    """A ``foxglove.Log`` (``file`` and ``line`` are not known: empty and 0)."""
    text = str(message).replace("\x00", "").rstrip()
    return {"timestamp": stamp(log_time_ns), "level": int(level), "message": text,
            "name": name, "file": "", "line": 0}


def event_text(kind: str, details: Mapping[str, Any]) -> str:
    """An event as one line: ``link_lost: silent_s=3.2``."""
    words = [f"{k}={v}" for k, v in details.items() if v is not None and k not in
             ("sysid", "compid")]
    return f"{kind}: {', '.join(words)}" if words else str(kind)


# --- the vehicle model ----------------------------------------------------------------------
MOTORS = ("m1", "m2", "m3", "m4")
#: (phi, theta) servo of each rotor; rotors 1 and 3 do not tilt.
TILT_SERVOS = ((None, None), ("s_phi2", "s_theta2"), (None, None), ("s_phi4", "s_theta4"))


@dataclass(frozen=True)
class ModelLook:
    """Sizes and colours of the drawn vehicle (the geometry itself is the airframe's)."""

    core_m: tuple[float, float, float] = (0.18, 0.18, 0.07)
    arm_width_m: float = 0.025
    rotor_radius_m: float = 0.12  # a 9.5 inch propeller
    rotor_thickness_m: float = 0.012
    #: Thrust arrow length per newton: hover thrust (4.7 N) is 0.28 m, about one arm.
    arrow_m_per_n: float = 0.06
    core_rgba: tuple[float, float, float, float] = (0.35, 0.37, 0.4, 1.0)
    arm_rgba: tuple[float, float, float, float] = (0.2, 0.2, 0.22, 1.0)
    front_rotor_rgba: tuple[float, float, float, float] = (0.85, 0.2, 0.2, 0.8)
    rotor_rgba: tuple[float, float, float, float] = (0.25, 0.45, 0.85, 0.8)
    tilting_rotor_rgba: tuple[float, float, float, float] = (0.95, 0.6, 0.1, 0.8)
    arrow_rgba: tuple[float, float, float, float] = (0.1, 0.8, 0.3, 1.0)


class RotorDrawing(NamedTuple):
    """One rotor as drawn, body FLU: where it is, its disc's orientation (local +z along the
    thrust), its tilts and thrust."""

    position_flu: tuple[float, float, float]
    disc_wxyz: tuple[float, float, float, float]
    tilt_phi_rad: float
    tilt_theta_rad: float
    thrust_n: float

    @property
    def axis_flu(self) -> tuple[float, float, float]:
        """The thrust direction C n_i (FLU: up for an untilted rotor)."""
        return ned_to_flu_scalar(*(float(c) for c in rotor_axis(self.tilt_phi_rad,
                                                                  self.tilt_theta_rad)))


def servo_angle_rad(airframe: Airframe, pwm_us: float) -> float:
    """K_s (PWM - centre) (2), the PWM clipped to the servo's range; a missing PWM is the
    servo's centre (untilted)."""
    if not math.isfinite(pwm_us):
        return 0.0
    pwm = min(max(pwm_us, airframe.servo_pwm_min_us), airframe.servo_pwm_max_us)
    return airframe.servo_gain_rad_per_us * (pwm - airframe.servo_centre_us)


def motor_thrust_n(airframe: Airframe, pwm_us: float) -> float:
    """T = k PWM^2 (1), (3); below the minimum PWM (or missing) the motor is stopped."""
    if not math.isfinite(pwm_us) or pwm_us < airframe.motor_pwm_min_us:
        return 0.0
    pwm = min(pwm_us, airframe.motor_pwm_max_us)
    return airframe.thrust_per_pwm2_n_per_us2 * pwm * pwm


Quaternion = tuple[float, float, float, float]


def _multiply(a: Quaternion, b: Quaternion) -> Quaternion:
    """Hamilton product a * b of (w, x, y, z) quaternions, as
    :func:`analysis.model.frames.quaternion_multiply` on plain floats (ten times faster on
    one pair, which is what a drawing multiplies)."""
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    return (aw * bw - ax * bx - ay * by - az * bz, aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx, aw * bz + ax * by - ay * bx + az * bw)


def disc_quaternion_flu(tilt_phi: float, tilt_theta: float) -> Quaternion:
    """The rotor disc's orientation in body FLU, local +z along the thrust.

    n_i of (5) is R (0, 0, -1) with R = Ry(theta) Rx(phi) in FRD, so the FRD rotation is
    q_y(theta) q_x(phi); in FLU it is C R C, whose +z is C n_i.
    """
    qx = (math.cos(tilt_phi / 2), math.sin(tilt_phi / 2), 0.0, 0.0)
    qy = (math.cos(tilt_theta / 2), 0.0, math.sin(tilt_theta / 2), 0.0)
    return quaternion_ned_to_flu_scalar(*_multiply(qy, qx))


def _vec(v: tuple[float, float, float]) -> dict[str, float]:
    return {"x": v[0], "y": v[1], "z": v[2]}


def _quat(q: tuple[float, float, float, float]) -> dict[str, float]:
    return {"x": q[1], "y": q[2], "z": q[3], "w": q[0]}


def _rgba(c: tuple[float, float, float, float]) -> dict[str, float]:
    return {"r": c[0], "g": c[1], "b": c[2], "a": c[3]}


def _pwm(values: Mapping[str, Any], name: str) -> float:
    """An output's PWM (us) from an actuator_outputs row; NaN when missing or not a number."""
    value = _number(values.get(name))
    return math.nan if value is None else value


_IDENTITY: Quaternion = (1.0, 0.0, 0.0, 0.0)
# +x (an arrow's direction) onto +z (the disc's axis): -90 degrees about y.
_X_TO_Z: Quaternion = (math.cos(-math.pi / 4), 0.0, math.sin(-math.pi / 4), 0.0)


class VehicleModel:
    """The ALIV3 as drawn for one airframe and look. What never moves in the body frame (the
    core and arms, each rotor's place, the sizes and colours) is built once, so a scene
    (:meth:`scene`, at up to 10 Hz per vehicle on the receive path) makes only the rotors'
    tilts and thrusts. The dicts built once are shared by every scene: they are written, not
    changed."""

    def __init__(self, airframe: Airframe = ALIV3, look: ModelLook = ModelLook()) -> None:
        self.airframe = airframe
        self.look = look
        #: r_1..r_4 in body FLU, m
        self.positions_flu = tuple(ned_to_flu_scalar(*(float(c) * airframe.arm_m for c in r))
                                   for r in ROTOR_POSITIONS_PER_ARM)
        cubes = [{"pose": {"position": _vec((0.0, 0.0, 0.0)), "orientation": _quat(_IDENTITY)},
                  "size": _vec(look.core_m), "color": _rgba(look.core_rgba)}]
        w = look.arm_width_m
        for x, y, z in self.positions_flu:
            length = math.hypot(x, y)
            cubes.append({"pose": {"position": _vec((x / 2, y / 2, z / 2)),
                                   "orientation": _quat(_IDENTITY)},
                          "size": _vec((length, w, w) if abs(x) >= abs(y) else (w, length, w)),
                          "color": _rgba(look.arm_rgba)})
        self._cubes = tuple(cubes)  # the core and the four arms
        self._positions = tuple(_vec(p) for p in self.positions_flu)
        d = 2 * look.rotor_radius_m
        self._disc_size = _vec((d, d, look.rotor_thickness_m))
        self._disc_colours = tuple(_rgba(look.front_rotor_rgba if i == 0 else
                                         look.tilting_rotor_rgba if TILT_SERVOS[i][0] else
                                         look.rotor_rgba) for i in range(4))
        self._arrow_colour = _rgba(look.arrow_rgba)
        self._untilted = disc_quaternion_flu(0.0, 0.0)

    def rotors(self, outputs: Mapping[str, Any] | None) -> tuple[RotorDrawing, ...]:
        """The four rotors for one actuator_outputs row ({m1..m4, s_phi2..s_theta4: us};
        None: untilted and stopped)."""
        values = outputs or {}
        airframe = self.airframe
        drawings = []
        for i, position in enumerate(self.positions_flu):
            phi_servo, theta_servo = TILT_SERVOS[i]
            if phi_servo is None or theta_servo is None:  # rotors 1 and 3 do not tilt
                phi = theta = 0.0
                disc = self._untilted
            else:
                phi = servo_angle_rad(airframe, _pwm(values, phi_servo))
                theta = servo_angle_rad(airframe, _pwm(values, theta_servo))
                disc = disc_quaternion_flu(phi, theta)
            drawings.append(RotorDrawing(position, disc, phi, theta,
                                         motor_thrust_n(airframe, _pwm(values, MOTORS[i]))))
        return tuple(drawings)

    def scene(self, log_time_ns: int, sysid: int, outputs: Mapping[str, Any] | None
              ) -> dict[str, Any]:
        """A ``foxglove.SceneUpdate``: the ALIV3 in ``base_link_<sysid>`` with its rotors as
        the PWMs in ``outputs`` command (see the module doc)."""
        rotors = self.rotors(outputs)
        arrow_m_per_n = self.look.arrow_m_per_n
        cylinders, arrows = [], []
        for i, rotor in enumerate(rotors):
            position = self._positions[i]
            cylinders.append({"pose": {"position": position,
                                       "orientation": _quat(rotor.disc_wxyz)},
                              "size": self._disc_size, "bottom_scale": 1.0, "top_scale": 1.0,
                              "color": self._disc_colours[i]})
            shaft = arrow_m_per_n * rotor.thrust_n
            running = shaft > 0
            arrows.append({"pose": {"position": position,
                                    "orientation": _quat(_multiply(rotor.disc_wxyz, _X_TO_Z))},
                           "shaft_length": shaft, "shaft_diameter": 0.012 if running else 0.0,
                           "head_length": 0.04 if running else 0.0,
                           "head_diameter": 0.03 if running else 0.0,
                           "color": self._arrow_colour})
        metadata = []
        for i in (1, 3):
            metadata.append({"key": f"rotor{i + 1}_tilt_phi_deg",
                             "value": f"{math.degrees(rotors[i].tilt_phi_rad):.1f}"})
            metadata.append({"key": f"rotor{i + 1}_tilt_theta_deg",
                             "value": f"{math.degrees(rotors[i].tilt_theta_rad):.1f}"})
        for i, rotor in enumerate(rotors):
            metadata.append({"key": f"rotor{i + 1}_thrust_n", "value": f"{rotor.thrust_n:.2f}"})
        entity = {"timestamp": stamp(log_time_ns), "frame_id": f"{BODY_FRAME_PREFIX}{sysid}",
                  "id": f"aliv3_{sysid}", "lifetime": {"sec": 0, "nsec": 0},
                  "frame_locked": True, "metadata": metadata, "arrows": arrows,
                  "cubes": list(self._cubes), "cylinders": cylinders}
        return {"deletions": [], "entities": [entity]}


_DEFAULT_LOOK = ModelLook()
#: the models drawn, by airframe and look (frozen dataclasses: equal ones draw the same)
_MODELS: dict[tuple[Airframe, ModelLook], VehicleModel] = {}


def vehicle_model_of(airframe: Airframe = ALIV3, look: ModelLook = _DEFAULT_LOOK
                     ) -> VehicleModel:
    """The (shared) :class:`VehicleModel` of ``airframe`` drawn with ``look``."""
    model = _MODELS.get((airframe, look))
    if model is None:
        if len(_MODELS) >= 8:  # a sweep over airframes must not grow it without end
            _MODELS.clear()
        model = _MODELS[(airframe, look)] = VehicleModel(airframe, look)
    return model


def rotor_drawings(airframe: Airframe, outputs: Mapping[str, Any] | None
                   ) -> tuple[RotorDrawing, ...]:
    """The four rotors for one actuator_outputs row (:meth:`VehicleModel.rotors`)."""
    return vehicle_model_of(airframe).rotors(outputs)


def vehicle_scene(log_time_ns: int, sysid: int, outputs: Mapping[str, Any] | None,
                  airframe: Airframe = ALIV3, look: ModelLook = _DEFAULT_LOOK
                  ) -> dict[str, Any]:
    """A ``foxglove.SceneUpdate`` of ``airframe`` (:meth:`VehicleModel.scene`)."""
    return vehicle_model_of(airframe, look).scene(log_time_ns, sysid, outputs)


# --- parameters -----------------------------------------------------------------------------
def parameter(log_time_ns: int, name: str, value: float, *, param_type: int | None = None,
              index: int = -1, count: int = -1, sysid: int = 0, compid: int = 0,
              source: str = "PARAM_VALUE") -> dict[str, Any]:
    """An ``aliv.Parameter``."""
    type_name = TYPE_NAMES.get(param_type, str(param_type)) if param_type is not None else ""
    return {"timestamp": stamp(log_time_ns), "name": str(name), "value": _number(value),
            "type": type_name, "index": int(index), "count": int(count), "sysid": int(sysid),
            "compid": int(compid), "source": source}


def parameter_set(log_time_ns: int, values: Mapping[str, float], sysid: int = 0,
                  compid: int = 0) -> dict[str, Any]:
    """An ``aliv.ParameterSet``."""
    items = [{"name": str(k), "value": _number(v)} for k, v in sorted(values.items())]
    return {"timestamp": stamp(log_time_ns), "sysid": int(sysid), "compid": int(compid),
            "count": len(items), "parameters": items}


# --- the writer both sides use --------------------------------------------------------------
#: Every Foxglove-type channel written here: topic -> (schema name, schema).
CHANNELS: dict[str, tuple[str, dict[str, Any]]] = {
    LOCATION_TOPIC: ("foxglove.LocationFix", LOCATION_FIX_SCHEMA),
    GPS_LOCATION_TOPIC: ("foxglove.LocationFix", LOCATION_FIX_SCHEMA),
    HOME_LOCATION_TOPIC: ("foxglove.LocationFix", LOCATION_FIX_SCHEMA),
    TRUTH_LOCATION_TOPIC: ("foxglove.LocationFix", LOCATION_FIX_SCHEMA),
    LOG_TOPIC: ("foxglove.Log", LOG_SCHEMA),
    VEHICLE_MODEL_TOPIC: ("foxglove.SceneUpdate", SCENE_UPDATE_SCHEMA),
    PARAMETERS_TOPIC: ("aliv.Parameter", PARAMETER_SCHEMA),
    PARAMETER_SET_TOPIC: ("aliv.ParameterSet", PARAMETER_SET_SCHEMA),
}


class FoxgloveWriter:
    """Writes the channels of :data:`CHANNELS` to a :class:`JsonSink` (the recorder)."""

    def __init__(self, sink: JsonSink) -> None:
        self.sink = sink
        self.counts: dict[str, int] = {}

    def write(self, log_time_ns: int, topic: str, payload: Mapping[str, Any] | None) -> None:
        if payload is None:
            return
        schema_name, schema = CHANNELS[topic]
        self.sink.json_message(log_time_ns, topic, schema_name, schema, payload)
        self.counts[topic] = self.counts.get(topic, 0) + 1

    @property
    def total(self) -> int:
        return sum(self.counts.values())


#: The decoded messages :class:`LiveFoxglove` turns into Foxglove channels.
LIVE_MESSAGES = frozenset({"GPS_RAW_INT", "GLOBAL_POSITION_INT", "HOME_POSITION",
                           "STATUSTEXT"})
#: GPS_RAW_INT fix types below this are no position (0 no GPS, 1 no fix).
_MIN_FIX_TYPE = 2


class LiveFoxglove(FoxgloveWriter):
    """The live station's Foxglove channels, from its decoded messages and events.

    The vehicle model is drawn at most ``model_rate_hz`` per vehicle (:meth:`model_due`):
    Foxglove keeps the last one until the next, and the servo tilts change slowly.
    """

    def __init__(self, sink: JsonSink, airframe: Airframe = ALIV3,
                 model_rate_hz: float = 10.0) -> None:
        super().__init__(sink)
        self.airframe = airframe
        self._model_period_s = 1.0 / model_rate_hz if model_rate_hz > 0 else math.inf
        self._last_model_t: dict[int, float] = {}

    def message(self, log_time_ns: int, msg_type: str, msg: MavlinkMessage, sysid: int,
                compid: int) -> None:
        """One decoded message of :data:`LIVE_MESSAGES` (others are ignored)."""
        frame = f"{BODY_FRAME_PREFIX}{sysid}"
        if msg_type == "GPS_RAW_INT":
            if msg.fix_type < _MIN_FIX_TYPE or (msg.lat == 0 and msg.lon == 0):
                return
            h_acc = getattr(msg, "h_acc", 0) or 0  # MAVLink 2 extensions, mm; 0: unknown
            v_acc = getattr(msg, "v_acc", 0) or 0
            self.write(log_time_ns, GPS_LOCATION_TOPIC, location_fix(
                log_time_ns, frame, msg.lat * 1e-7, msg.lon * 1e-7, msg.alt * 1e-3,
                h_acc * 1e-3 if h_acc else math.nan, v_acc * 1e-3 if v_acc else math.nan))
        elif msg_type == "GLOBAL_POSITION_INT":
            if msg.lat == 0 and msg.lon == 0:
                return
            self.write(log_time_ns, LOCATION_TOPIC, location_fix(
                log_time_ns, frame, msg.lat * 1e-7, msg.lon * 1e-7, msg.alt * 1e-3))
        elif msg_type == "HOME_POSITION":
            self.write(log_time_ns, HOME_LOCATION_TOPIC, location_fix(
                log_time_ns, f"home_{sysid}", msg.latitude * 1e-7, msg.longitude * 1e-7,
                msg.altitude * 1e-3))
        elif msg_type == "STATUSTEXT":
            text = msg.text.decode("utf-8", "replace") if isinstance(msg.text, bytes) \
                else str(msg.text)
            self.write(log_time_ns, LOG_TOPIC, log_entry(
                log_time_ns, level_of_severity(msg.severity), plain_text(text),
                f"vehicle {sysid} component {compid}"))

    def vehicle_message(self, log_time_ns: int, message: VehicleSaid) -> None:
        """One of PX4's events as text (a ``flightdata.decoder.VehicleMessage``), in the
        log panel beside the STATUSTEXTs."""
        self.write(log_time_ns, LOG_TOPIC, log_entry(
            log_time_ns, level_of_name(message.severity), message.text,
            f"vehicle {message.sysid} component {message.compid}"))

    def event(self, log_time_ns: int, kind: str, details: Mapping[str, Any]) -> None:
        """A ground-station event, in the log panel."""
        level = WARNING if kind in WARNING_EVENTS else INFO
        sysid = details.get("sysid")
        name = "ground station" if sysid is None else f"ground station: vehicle {sysid}"
        self.write(log_time_ns, LOG_TOPIC, log_entry(log_time_ns, level,
                                                     event_text(kind, details), name))

    def parameter(self, log_time_ns: int, sysid: int, compid: int, name: str, value: float,
                  param_type: int | None, index: int, count: int) -> None:
        self.write(log_time_ns, PARAMETERS_TOPIC, parameter(
            log_time_ns, name, value, param_type=param_type, index=index, count=count,
            sysid=sysid, compid=compid))

    def parameter_set(self, log_time_ns: int, sysid: int, compid: int,
                      values: Mapping[str, float]) -> None:
        self.write(log_time_ns, PARAMETER_SET_TOPIC,
                   parameter_set(log_time_ns, values, sysid, compid))

    def model_due(self, sysid: int, t_s: float) -> bool:
        """Whether vehicle ``sysid``'s model is to be drawn at ground time ``t_s``."""
        return t_s - self._last_model_t.get(sysid, -math.inf) >= self._model_period_s

    def vehicle_model(self, log_time_ns: int, sysid: int, t_s: float,
                      outputs: Mapping[str, Any] | None) -> None:
        self._last_model_t[sysid] = t_s
        self.write(log_time_ns, VEHICLE_MODEL_TOPIC,
                   vehicle_scene(log_time_ns, sysid, outputs, self.airframe))
