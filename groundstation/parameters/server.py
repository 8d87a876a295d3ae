"""The MAVLink parameter protocol, served from the flight controller's parameters.

PARAM_REQUEST_LIST streams every PARAM_VALUE (with ``param_count`` and ``param_index``),
PARAM_REQUEST_READ answers one by name or index, PARAM_SET validates the value
(:func:`~analysis.control.flight_params.check_param`), applies it through
:meth:`~analysis.control.flight_controller.FlightController.set_param` so that it takes effect in
flight (new LQR weights redesign the gains at once) and answers with the stored value; a
value that is refused is answered with the unchanged one and a STATUSTEXT saying why, which
is what PX4 does. With several links (PX4 runs one MAVLink instance per link) the answers go
to the link that asked, and a value that changed goes out on every link, as PX4's parameter
manager sends each changed parameter on each instance (``mavlink_parameters.cpp``).

Integer parameters travel as PX4 sends them: MAV_PARAM_TYPE_INT32 with the integer's bytes
in the float field (MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE), not a float of the same
value.
"""

from __future__ import annotations

from collections.abc import Callable

from analysis.control.flight_controller import FlightController
from analysis.control.flight_params import PARAM_SPECS, PARAMS, ParamSpec
from flightdata.mavlink.dialect import mavlink
from flightdata.mavlink.param_values import decode_value, encode_value

#: Parameters a ground station may read but not write here.
READ_ONLY = frozenset({"SYS_HITL"})  # the simulated vehicle is SITL by construction


def encode_param(spec: ParamSpec, value: float) -> tuple[float, int]:
    """(param_value, param_type) of a value, PX4's byte-wise encoding for integers."""
    if spec.integer:
        int32 = mavlink.MAV_PARAM_TYPE_INT32
        return encode_value(value, int32, bytewise=True), int32
    return float(value), mavlink.MAV_PARAM_TYPE_REAL32


class ParamServer:
    """Answers the parameter messages of one link; ``send`` and ``say`` go to that link."""

    def __init__(self, mav: mavlink.MAVLink, controller: FlightController,
                 send: Callable[[mavlink.MAVLink_message], None],
                 say: Callable[[int, str], None],
                 broadcast: Callable[[mavlink.MAVLink_message], None] | None = None) -> None:
        self.mav = mav
        self.controller = controller
        self.send = send
        self.say = say
        self.broadcast = broadcast or send
        self.names = [p.name for p in PARAMS]
        self.index_of = {name: i for i, name in enumerate(self.names)}
        self.sets_accepted = 0
        self.sets_refused = 0

    def param_value(self, name: str) -> mavlink.MAVLink_message:
        spec = PARAM_SPECS[name]
        value, kind = encode_param(spec, self.controller.params[name])
        return self.mav.param_value_encode(name.encode("ascii"), value, kind, len(self.names),
                                           self.index_of[name])

    def on_request_list(self, _msg: mavlink.MAVLink_message) -> None:
        for name in self.names:
            self.send(self.param_value(name))

    def on_request_read(self, msg: mavlink.MAVLink_message) -> None:
        if msg.param_index >= 0:
            if msg.param_index < len(self.names):
                self.send(self.param_value(self.names[msg.param_index]))
            return  # PX4 stays silent about a parameter it does not have
        name = _name(msg.param_id)
        if name in self.index_of:
            self.send(self.param_value(name))

    def on_set(self, msg: mavlink.MAVLink_message) -> None:
        name = _name(msg.param_id)
        if name not in self.index_of:
            self.sets_refused += 1
            self.say(mavlink.MAV_SEVERITY_WARNING, f"param set: no parameter {name}")
            return
        if name in READ_ONLY:
            self.sets_refused += 1
            self.say(mavlink.MAV_SEVERITY_WARNING, f"param set: {name} is read-only")
        else:
            try:
                value = decode_value(msg.param_value, msg.param_type, bytewise=True)
                self.controller.set_param(name, value)
                self.sets_accepted += 1
            except ValueError as exc:
                self.sets_refused += 1
                self.say(mavlink.MAV_SEVERITY_WARNING, f"param set: {exc}")
            else:
                self.broadcast(self.param_value(name))  # changed: every link hears it
                return
        self.send(self.param_value(name))


def _name(param_id: str | bytes) -> str:
    if isinstance(param_id, bytes):
        param_id = param_id.split(b"\0", 1)[0].decode("ascii", errors="replace")
    return param_id.strip("\0").strip()
