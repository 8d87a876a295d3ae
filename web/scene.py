"""The 3D scene: ground grid, the ALIV3 (body, arms, rotor discs, thrust arrows, body axes),
its trail, and a ghost of the attitude setpoint.

Nodes (viser's frames, :mod:`web.frames`: world x north, y west, z up; body x forward, y left,
z up)::

    /ground                 grid, 1 m cells
    /north, /east           compass labels
    /vehicle                the body: position and attitude        (handle: body)
    /vehicle/rotor{1..4}    at r_i, tilted (rotors 2 and 4)        (handles: rotors)
    /vehicle/thrust         T_i n_i arrows, the rotors with thrust (handle: thrust)
    /vehicle/axes           the FRD body axes (forward, right, down)
    /setpoint               the attitude setpoint at the vehicle   (handle: setpoint)
    /trail                  the path flown                         (handle: trail)

Every pose comes from :mod:`web.geometry`; :meth:`VehicleScene.show` applies one
:class:`SceneFrame` in one ``server.atomic()`` block, so a client never draws half a frame.

The axes and the thrust arrows are one arrows node each, not one per arrow: viser's client
draws an arrows node as two instanced meshes that cull and re-upload their instances on each
frame it renders, so one node per arrow made 34 draws, 6.5 texture and 13 buffer uploads a
frame, and two nodes make 26, 2.2 and 4.3 (counted in the page). In a software-rendered
browser the time of a frame did not measurably change (it is the pixels).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import viser

from web.frames import frd_to_viser
from web.geometry import IDLE, NodePose, RotorState, VehicleModel, rotor_poses, thrust_arrows

CORE_COLOR = (70, 80, 95)
NOSE_COLOR = (214, 39, 40)
ARM_COLOR = (120, 128, 140)
#: One colour per spin direction (+1, -1).
SPIN_COLORS = {1: (90, 160, 230), -1: (240, 170, 60)}
#: The tilting rotors' axis: a mast through the hub shows the tilt with the motor stopped.
MAST_COLOR = (214, 39, 40)
THRUST_COLOR = (255, 120, 0)
GHOST_COLOR = (46, 160, 67)
TRAIL_COLOR = (130, 60, 200)


@dataclass(frozen=True)
class SceneConfig:
    grid_m: float = 20.0
    #: The grid's cells (a section line every five).
    cell_m: float = 1.0
    #: Where the camera looks first (the demo flies at 2-4 m over the origin) and from where,
    #: relative to it: behind the vehicle's left and above, about 1.9 m away, so that the
    #: 0.5 m vehicle fills a good part of the view.
    camera_look_at: tuple[float, float, float] = (0.0, 0.0, 2.2)
    camera_offset: tuple[float, float, float] = (-1.3, 1.1, 0.8)
    #: The camera follows the vehicle (moving with it, keeping the user's angle and
    #: distance) when the vehicle has moved this far from where it looks (m).
    follow_step_m: float = 0.02
    trail_points: int = 600
    #: Thrust arrows are redrawn only when an end moves by this much (m): each redraw
    #: rebuilds the arrow in the browser, and the motor PWM's jitter in hover would otherwise
    #: rebuild all four on every frame for changes too small to see.
    arrow_step_m: float = 0.005
    #: The ground shadow is a depth cue; in a software-rendered browser (no GPU) it costs
    #: most of each frame.
    shadows: bool = True


@dataclass(frozen=True)
class SceneFrame:
    """One picture of the vehicle. ``body`` None: no attitude yet (the model stays put)."""

    body: NodePose | None
    rotors: RotorState = IDLE
    setpoint_wxyz: np.ndarray | None = None
    #: The path flown (N x 3, viser world), None: leave the trail as it is.
    trail: np.ndarray | None = None


class VehicleScene:
    def __init__(self, server: viser.ViserServer, model: VehicleModel,
                 config: SceneConfig | None = None) -> None:
        self.server = server
        self.model = model
        self.config = cfg = config or SceneConfig()
        scene = server.scene
        d = model.arm_m
        scene.configure_default_lights(cast_shadow=cfg.shadows)
        self.ground = scene.add_grid("/ground", width=cfg.grid_m, height=cfg.grid_m,
                                     cell_size=cfg.cell_m, section_size=5.0 * cfg.cell_m,
                                     plane="xy")
        scene.add_label("/north", "N (x)", position=(cfg.grid_m / 2, 0.0, 0.0))
        scene.add_label("/east", "E", position=(0.0, -cfg.grid_m / 2, 0.0))
        server.initial_camera.position = tuple(np.add(cfg.camera_look_at, cfg.camera_offset))
        server.initial_camera.look_at = cfg.camera_look_at

        self.body = scene.add_frame("/vehicle", show_axes=False)
        self._add_airframe("/vehicle", d, opacity=None)
        # FRD body axes: forward, right, down (viser's body y is left and z up)
        axes = np.array([[[0, 0, 0], [0.35, 0, 0]], [[0, 0, 0], [0, -0.35, 0]],
                         [[0, 0, 0], [0, 0, -0.35]]], dtype=float)
        scene.add_arrows("/vehicle/axes", axes,
                         np.array([(230, 30, 30), (30, 170, 30), (30, 60, 230)], np.uint8),
                         shaft_radius=0.006, head_radius=0.015, head_length=0.04)

        self.rotors: list[viser.FrameHandle] = []
        for i, pose in enumerate(rotor_poses(model, IDLE)):
            rotor = scene.add_frame(f"/vehicle/rotor{i + 1}", show_axes=False,
                                    position=pose.position, wxyz=pose.wxyz)
            scene.add_cylinder(f"/vehicle/rotor{i + 1}/disc", radius=model.rotor_radius_m,
                               height=0.012, color=SPIN_COLORS[model.spins[i]], opacity=0.75,
                               radial_segments=24)
            scene.add_cylinder(f"/vehicle/rotor{i + 1}/hub", radius=0.018, height=0.05,
                               color=CORE_COLOR)
            if model.tilting and i in (1, 3):  # rotors 2 and 4 tilt on their servos
                scene.add_cylinder(f"/vehicle/rotor{i + 1}/mast", radius=0.006, height=0.16,
                                   position=(0.0, 0.0, 0.04), color=MAST_COLOR,
                                   radial_segments=8)
            self.rotors.append(rotor)
        self.thrust = scene.add_arrows("/vehicle/thrust", thrust_arrows(model, IDLE),
                                       THRUST_COLOR, shaft_radius=0.008, head_radius=0.02,
                                       head_length=0.05, visible=False)

        self.setpoint = scene.add_frame("/setpoint", show_axes=False, visible=False)
        self._add_airframe("/setpoint", d, opacity=0.3, color=GHOST_COLOR)
        self.trail = scene.add_line_segments("/trail", np.zeros((1, 2, 3)), TRAIL_COLOR,
                                             thickness=2.0, thickness_units="screen",
                                             visible=False)

    def _add_airframe(self, parent: str, d: float, opacity: float | None,
                      color: tuple[int, int, int] | None = None) -> None:
        scene = self.server.scene
        scene.add_box(f"{parent}/core", dimensions=(0.18, 0.12, 0.07),
                      color=color or CORE_COLOR, opacity=opacity)
        # one arm from the core to each rotor (viser body: x forward, y left); the arms to
        # the front are red, so that the nose reads from any angle
        for i, r in enumerate(frd_to_viser(self.model.rotor_positions_frd)):
            yaw = math.atan2(r[1], r[0])
            front = r[0] > 0.05 * d
            scene.add_box(f"{parent}/arm{i + 1}", dimensions=(d, 0.03, 0.02),
                          position=tuple(r / 2), wxyz=(math.cos(yaw / 2), 0, 0, math.sin(yaw / 2)),
                          color=color or (NOSE_COLOR if front else ARM_COLOR), opacity=opacity)

    def show(self, frame: SceneFrame) -> None:
        """Apply one frame (pose, rotors, setpoint ghost, trail) atomically."""
        with self.server.atomic():
            if frame.body is not None:
                self.body.position = frame.body.position
                self.body.wxyz = frame.body.wxyz
            for rotor, pose in zip(self.rotors, rotor_poses(self.model, frame.rotors),
                                   strict=True):
                rotor.wxyz = pose.wxyz
            arrows = thrust_arrows(self.model, frame.rotors)
            step = self.config.arrow_step_m
            if step > 0.0:
                arrows = np.round(arrows / step) * step
            # the spinning rotors' arrows (viser sends the points only when they change); with
            # none spinning the node is hidden: an arrows node cannot hold no arrows
            spinning = np.asarray(frame.rotors.thrust_n) > 0.0
            if spinning.any():
                self.thrust.points = arrows[spinning]
            self.thrust.visible = bool(spinning.any())
            ghost = frame.setpoint_wxyz is not None and frame.body is not None
            if frame.setpoint_wxyz is not None and frame.body is not None:
                self.setpoint.position = frame.body.position
                self.setpoint.wxyz = frame.setpoint_wxyz
            self.setpoint.visible = ghost
            if frame.trail is not None:
                self._show_trail(frame.trail)

    def _show_trail(self, points: np.ndarray) -> None:
        points = points[np.isfinite(points).all(axis=1)]
        if len(points) < 2:
            self.trail.visible = False
            return
        n = self.config.trail_points
        if len(points) > n:  # evenly thinned, the newest point kept
            points = points[np.linspace(0, len(points) - 1, n).round().astype(int)]
        self.trail.points = np.stack([points[:-1], points[1:]], axis=1)
        self.trail.visible = True


class CameraFollow:
    """Moves every client's camera with the vehicle: camera and look-at point by the same
    step (viser's ``camera.position`` setter moves both), so the user's angle and distance,
    orbited or zoomed in the browser, are kept.

    A client is left alone until it shows the view's initial camera (``server.initial_camera``:
    :class:`SceneConfig`'s 1.9 m behind the vehicle). A page reports viser's own default
    camera first (5.2 m from the origin) and takes the initial one a few seconds later on a
    software renderer; a follow in between moved that default camera, the page then kept it,
    and the live view (which follows from its first tick) showed the vehicle small from 5.2 m
    where the replay (which follows only when the cursor moves) showed it from 1.9 m. A page
    that never reports the initial camera (a URL that sets its own) is followed after
    ``settle_s`` all the same."""

    def __init__(self, server: viser.ViserServer, step_m: float, enabled: bool = True,
                 settle_s: float = 10.0, clock: Callable[[], float] = time.monotonic) -> None:
        self.server = server
        self.step_m = step_m
        self.enabled = enabled
        self.settle_s = settle_s
        self._clock = clock
        # a client whose tab closed stays in get_clients() a moment: moving its camera then
        # makes viser warn of a message on a closed connection
        self._gone: set[int] = set()
        self._connected: dict[int, float] = {}  # when each client connected
        self._ready: set[int] = set()  # clients that have shown the initial camera
        server.on_client_disconnect(lambda client: self._gone.add(client.client_id))
        server.on_client_connect(self._watch)

    def _watch(self, client: viser.ClientHandle) -> None:
        """Note when ``client`` came, and mark it ready when its camera shows the initial one
        (its reports arrive whatever the follow is doing: a paused replay follows nothing)."""
        self._connected.setdefault(client.client_id, self._clock())
        client.camera.on_update(lambda camera: self._check(client.client_id, camera))

    def _check(self, client_id: int, camera: viser.CameraHandle) -> None:
        initial = self.server.initial_camera
        if (np.allclose(camera.position, initial.position, atol=1e-2)
                and np.allclose(camera.look_at, initial.look_at, atol=1e-2)):
            self._ready.add(client_id)

    def _settled(self, client_id: int, camera: viser.CameraHandle) -> bool:
        """The client has shown the initial camera, or has had time to."""
        if client_id not in self._ready:
            self._check(client_id, camera)
        if client_id not in self._ready:
            since = self._connected.setdefault(client_id, self._clock())
            if self._clock() - since < self.settle_s:
                return False
            self._ready.add(client_id)
        return True

    def follow(self, target: np.ndarray) -> int:
        """Point the cameras at ``target`` (viser world); how many moved."""
        if not self.enabled or not np.isfinite(target).all():
            return 0
        moved = 0
        for client in self.server.get_clients().values():
            if client.client_id in self._gone:
                continue
            camera = client.camera
            try:
                if not self._settled(client.client_id, camera):
                    continue
                delta = np.asarray(target, dtype=float) - camera.look_at
                if float(np.linalg.norm(delta)) < self.step_m:
                    continue
                camera.position = camera.position + delta
            except (AssertionError, ValueError):  # no camera state from that client yet
                continue
            moved += 1
        return moved
