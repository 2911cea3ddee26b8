"""The simulated cell, composed of its parts, behind a Gymnasium-like interface.

:class:`Scene` holds a PyBullet world (``world``: client, gravity, time step, pedestal, table,
belt, floor), the UR5 (``arm``: loading, IK, limited joint reference, motors), its suction cup
(``gripper``), the boxes (``boxes``: bodies driven along their trajectories), the safety checks
(``checks``) and a camera (``camera``). Its interface is the one a Gymnasium environment wraps:

- ``reset(positions=None) -> Observation``: arm at home, suction off, boxes at frame 0;
- ``step(command) -> (Observation, terminated, truncated, info)``: apply a :class:`Command`
  (suction on/off, then a cup-tip target through IK), advance one physics step of DT, check.
  A scene fault (IK out of reach, a box out of the workspace, NaN state) ends the episode:
  ``terminated`` is True and ``info["fault"]`` says why (on an IK fault the physics is not
  stepped).
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
import pybullet as pb

from ladybot.sim import camera
from ladybot.sim.arm import HOME, UR5Arm
from ladybot.sim.boxes import Boxes, check_trajectories
from ladybot.sim.checks import SceneFault, check_state
from ladybot.sim.gripper import SuctionGripper
from ladybot.sim.world import add_static_bodies, connect, disconnect

__all__ = ["HOME", "Command", "Observation", "Scene", "SceneFault"]

CHECK_MARGIN = 0.08
"""How far a box centre may leave the workspace before the scene faults [m]."""


@dataclass(frozen=True)
class Command:
    """One step's command.

    target: (3,) cup-tip target [m] (IK, then the limited joint reference), or None to keep the
    current joint goal; suction: on (attach the touching box, or keep holding) or off (release).
    """

    target: np.ndarray | None = None
    suction: bool = False


@dataclass(frozen=True)
class Observation:
    """The simulated state after a reset or a step.

    frame: frames simulated since the reset; boxes (N, 3): simulated box centres [m];
    cup (3,): cup-tip position [m]; q, dq (6,): joint positions [rad] and velocities [rad/s];
    held: the box the suction holds (None if none); touching: boxes the cup touches, closest
    first; knocked: boxes knocked off their paths since the reset.
    """

    frame: int
    boxes: np.ndarray
    cup: np.ndarray
    q: np.ndarray
    dq: np.ndarray
    held: int | None
    touching: tuple[int, ...]
    knocked: tuple[int, ...] = ()


class Scene:
    """The simulated cell. All mutable simulation state lives in its parts.

    positions: (N, T, 3) box-centre trajectories [m] the boxes follow until grasped.
    gui: open PyBullet's GUI instead of headless DIRECT. max_frames: ``step`` reports
    ``truncated`` from this many frames on (None: never).
    """

    def __init__(self, positions: np.ndarray, gui: bool = False, max_frames: int | None = None) -> None:
        positions = check_trajectories(positions)
        self.max_frames = max_frames
        self.frame = 0
        self.client = connect(gui)
        self._closed = False
        self.arm: UR5Arm | None = None
        try:
            self.arm = UR5Arm(self.client)
            self.gripper = SuctionGripper(self.client, self.arm.robot, self.arm.cup_link)
            self.static = add_static_bodies(self.client)
            self.arm.ignore_mount(self.static.pedestal)
            self.boxes = Boxes(
                self.client, positions,
                static=(self.static.pedestal, self.static.table, self.static.belt), robot=self.arm.robot,
            )
            self.gripper.targets = self.boxes.bodies
            self.markers = camera.Markers(self.client)
            self.home_q = self.arm.compute_home()
            self.reset()
        except Exception:
            self.close()
            raise

    @property
    def n_boxes(self) -> int:
        """Number of boxes N."""
        return self.boxes.n

    @property
    def held(self) -> int | None:
        """The box the suction holds (None if none)."""
        return self.gripper.held

    # ----------------------------------------------------------------- gym-like interface
    def reset(self, positions: np.ndarray | None = None) -> Observation:
        """Arm at home, suction off, boxes at frame 0; optionally new (N, T, 3) trajectories
        (same N) so one scene serves many episodes. Returns the first observation."""
        positions = self.boxes.positions if positions is None else check_trajectories(positions, self.n_boxes)
        self.gripper.release()
        self.gripper.broke = None
        self.arm.reset_joints(self.home_q)
        self.frame = 0
        self.boxes.reset(positions)
        return self.observe()

    def step(self, command: Command | None = None) -> tuple[Observation, bool, bool, dict]:
        """Apply ``command`` (None: keep the joint goal, suction off), then one physics step.

        Returns (observation, terminated, truncated, info); ``terminated`` on a scene fault,
        with ``info["fault"]`` its message (else None); ``info["seal_broke"]``: why the seal
        broke in this step (else None); ``info["knocked"]``: {box: reason} of the boxes knocked
        off their paths since the reset; ``info["ik_s"]``: wall time of this step's IK [s].
        """
        command = command or Command()
        ik_s = 0.0
        try:
            if command.suction:
                self.gripper.activate()
            else:
                self.gripper.release()
            if command.target is not None:
                tic = time.perf_counter()
                self.arm.command_position(command.target)
                ik_s = time.perf_counter() - tic
            self.boxes.drive(self.frame, self.gripper.held)
            self.arm.drive()
            self.gripper.apply()  # the held box's spring-damper forces for this step
            pb.stepSimulation(physicsClientId=self.client)
            self.arm.stepped()
            self.boxes.stepped()
            self.frame += 1
            broke = self.gripper.check_seal(self.frame)
            obs = self.observe()
            check_state(self.frame, obs.q, obs.dq, obs.boxes, CHECK_MARGIN)
            fault = None
        except SceneFault as exc:
            fault, broke = str(exc), None
            obs = self.observe()
        truncated = self.max_frames is not None and self.frame >= self.max_frames
        info = {"fault": fault, "seal_broke": broke, "knocked": dict(self.boxes.knocked), "ik_s": ik_s}
        return obs, fault is not None, truncated, info

    def observe(self) -> Observation:
        """The current :class:`Observation`."""
        q, dq = self.arm.joint_state()
        boxes, cup = self.boxes.centres(), self.arm.cup_position()
        return Observation(
            frame=self.frame, boxes=boxes, cup=cup, q=q, dq=dq,
            held=self.gripper.held, touching=tuple(self.gripper.touching(cup=cup, boxes=boxes)),
            knocked=tuple(sorted(self.boxes.knocked)),
        )

    def check(self, margin: float = CHECK_MARGIN) -> None:
        """SceneFault if any state is NaN or a box is outside the workspace (+ margin [m])."""
        q, dq = self.arm.joint_state()
        check_state(self.frame, q, dq, self.boxes.centres(), margin)

    # ----------------------------------------------------------------- rendering
    def set_markers(self, points: np.ndarray, radius: float = 0.012) -> None:
        """Show visual-only white spheres at ``points`` (M, 3) (no collision); M may vary."""
        self.markers.show(points, radius)

    def render(self, width: int = 320, height: int = 240, **view) -> np.ndarray:
        """Camera image (height, width, 3) uint8 (see :func:`ladybot.sim.camera.render`)."""
        return camera.render(self.client, width, height, **view)

    # ----------------------------------------------------------------- lifetime
    def close(self) -> None:
        """Disconnect the physics client (idempotent)."""
        if self._closed:
            return
        self._closed = True
        if self.arm is not None:
            self.arm.close()
        disconnect(self.client)

    def __enter__(self) -> Scene:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
