"""PyBullet table-top scene: UR5 + suction cup on a pedestal, table, conveyor belt, 3 boxes.

Frame: robot base at the origin, the conveyor belt's surface is the plane z = 0 (the table top
lies 5 mm under it, the belt being 5 mm thick), workspace x in [0.30, 0.70], y in
[-0.40, 0.40] m. The robot stands on a pedestal whose top is flush with the belt. Boxes
(0.089 x 0.110 x 0.035 m, the YCB pudding box) lie flat, centre at z = 0.0175, and keep
their orientation.

The UR5 comes from ``example-robot-data`` (``ur5_joint_limited_robot.urdf``: every joint within
[-pi, pi], inside the real arm's +-2 pi), with a suction cup link (5 cm, radius 2 cm, compliant
contact) added at ``tool0``; its origin, the IK point, is the cup tip. Joints are driven by
position motors with the URDF efforts and a velocity cap of pi rad/s (the datasheet's
180 deg/s), tracking a joint reference that moves towards the IK goal at most 0.95 pi rad/s
and 40 rad/s^2. Inverse kinematics runs on a kinematic twin of the arm in a second, private
physics client, so the check that IK reached the point (forward kinematics of the solution)
never disturbs the simulated arm.

Boxes are dynamic bodies reset to their trajectory (position and velocity) every step until
one is grasped; the grasped box is then left to the physics, held by the suction constraint
alone.
"""

from __future__ import annotations

import importlib.metadata
import math
import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pybullet as pb

from ladybot.errors import LadybotError
from ladybot.sim.controller import joint_reference_step

DT = 1.0 / 240.0
BOX_SIZE = (0.089, 0.110, 0.035)
"""Pudding box full extents (x, y, z) [m]."""
BOX_MASS = 0.187
WORKSPACE_X = (0.30, 0.70)
WORKSPACE_Y = (-0.40, 0.40)
JOINT_SPEED_LIMIT = math.pi
"""UR5 datasheet joint speed, 180 deg/s [rad/s]."""
JOINT_ACCEL_LIMIT = 40.0
"""Joint acceleration cap of the reference the motors track [rad/s^2] (our choice: without it
the wrist motors' 28 N m cannot hold their joints under 180 deg/s while the elbow brakes)."""
MOTOR_SPEED_CAP = 0.99 * JOINT_SPEED_LIMIT
"""``maxVelocity`` given to the motors [rad/s]: 1 % under the limit, because a saturated motor
overshoots its cap by ~1e-4 rad/s."""
REFERENCE_SPEED = 0.95 * JOINT_SPEED_LIMIT
"""Speed cap of the joint reference [rad/s], under the motors' cap so tracking lag can be
made up without saturating."""
CUP_RADIUS = 0.02
CUP_LENGTH = 0.05
SUCTION_MAX_FORCE = 60.0
"""Strength of the suction constraint [N]."""
CUP_CONTACT_STIFFNESS = 5000.0
CUP_CONTACT_DAMPING = 100.0
"""The cup's contact is compliant [N/m, N s/m], like a suction cup's bellows: a rigid cup
meeting a box that is driven along its trajectory kicks the wrist over 180 deg/s."""
TOOL_DOWN = (1.0, 0.0, 0.0, 0.0)
"""Quaternion (x, y, z, w) of the cup frame with its z axis pointing down (world -z)."""
HOME = np.array([0.45, 0.0, 0.30])
"""Cup-tip home position above the workspace [m]."""
_URDF_REL = "example-robot-data/robots/ur_description/urdf/ur5_joint_limited_robot.urdf"
_REST_POSE = (0.0, -1.9, 1.9, -1.57, -1.57, 0.0)
_BOX_COLOURS = ((0.85, 0.2, 0.2, 1.0), (0.2, 0.45, 0.85, 1.0), (0.2, 0.7, 0.3, 1.0))


class SceneFault(Exception):
    """A condition that ends an episode as a fail pick: unreachable IK, box out, NaN state."""


def robot_data_share() -> Path:
    """The ``share`` directory of the installed ``example-robot-data`` (holds its URDFs)."""
    dist = importlib.metadata.distribution("example-robot-data")
    share = Path(str(dist.locate_file("cmeel.prefix/share")))
    if not (share / _URDF_REL).is_file():
        raise LadybotError(f"example-robot-data is installed but {_URDF_REL} is missing in {share}")
    return share


def _ur5_with_cup_urdf(share: Path) -> str:
    """The UR5 URDF text with a suction cup link fixed to ``tool0`` (origin at the cup tip)."""
    # package:// paths made absolute: the edited copy lives outside the package tree
    text = (share / _URDF_REL).read_text().replace("package://", f"{share.as_posix()}/")
    cup = f"""
  <link name="suction_cup">
    <visual>
      <origin xyz="0 0 {-CUP_LENGTH / 2}"/>
      <geometry><cylinder radius="{CUP_RADIUS}" length="{CUP_LENGTH}"/></geometry>
      <material name="cup_grey"><color rgba="0.25 0.25 0.25 1"/></material>
    </visual>
    <collision>
      <origin xyz="0 0 {-CUP_LENGTH / 2}"/>
      <geometry><cylinder radius="{CUP_RADIUS}" length="{CUP_LENGTH}"/></geometry>
    </collision>
    <inertial>
      <mass value="0.05"/>
      <origin xyz="0 0 {-CUP_LENGTH / 2}"/>
      <inertia ixx="1e-5" ixy="0" ixz="0" iyy="1e-5" iyz="0" izz="1e-5"/>
    </inertial>
  </link>
  <joint name="tool0-suction_cup" type="fixed">
    <parent link="tool0"/>
    <child link="suction_cup"/>
    <origin xyz="0 0 {CUP_LENGTH}" rpy="0 0 0"/>
  </joint>
</robot>"""
    idx = text.rfind("</robot>")
    if idx < 0:
        raise LadybotError("UR5 URDF has no closing </robot> tag")
    return text[:idx] + cup + text[idx + len("</robot>") :]


def _load_ur5(client: int, share: Path) -> int:
    pb.setAdditionalSearchPath(str(share), physicsClientId=client)
    with tempfile.TemporaryDirectory(prefix="ladybot-ur5-") as tmp:
        path = Path(tmp) / "ur5_suction.urdf"
        path.write_text(_ur5_with_cup_urdf(share))
        return pb.loadURDF(
            str(path), [0, 0, 0], useFixedBase=True, physicsClientId=client
        )


@dataclass(frozen=True)
class _Arm:
    joints: tuple[int, ...]
    lower: np.ndarray
    upper: np.ndarray
    effort: np.ndarray
    cup_link: int


def _arm_info(client: int, body: int) -> _Arm:
    joints, lower, upper, effort, cup = [], [], [], [], -1
    for j in range(pb.getNumJoints(body, physicsClientId=client)):
        info = pb.getJointInfo(body, j, physicsClientId=client)
        if info[2] == pb.JOINT_REVOLUTE:
            joints.append(j)
            lower.append(info[8])
            upper.append(info[9])
            effort.append(info[10])
        if info[12].decode() == "suction_cup":
            cup = j
    if len(joints) != 6 or cup < 0:
        raise LadybotError("UR5 URDF did not load as 6 revolute joints plus a suction cup")
    return _Arm(tuple(joints), np.array(lower), np.array(upper), np.array(effort), cup)


def _static_box(client: int, half: tuple[float, float, float], pos, rgba) -> int:
    col = pb.createCollisionShape(pb.GEOM_BOX, halfExtents=half, physicsClientId=client)
    vis = pb.createVisualShape(
        pb.GEOM_BOX, halfExtents=half, rgbaColor=rgba, physicsClientId=client
    )
    return pb.createMultiBody(0.0, col, vis, pos, physicsClientId=client)


class Scene:
    """The simulated cell. All mutable simulation state lives here.

    positions: (N, T, 3) box-centre trajectories [m] the boxes follow until grasped.
    gui: open PyBullet's GUI instead of headless DIRECT.
    """

    def __init__(self, positions: np.ndarray, gui: bool = False) -> None:
        positions = np.asarray(positions, dtype=float)
        if positions.ndim != 3 or positions.shape[2] != 3 or positions.shape[1] < 2:
            raise LadybotError(f"positions must be (N, T, 3) with T >= 2, got {positions.shape}")
        if positions.shape[0] < 1 or not np.all(np.isfinite(positions)):
            raise LadybotError("positions must hold at least one box and only finite numbers")
        self.positions = positions
        self.velocities = np.gradient(positions, DT, axis=1)
        self.n_boxes = positions.shape[0]
        self.frame = 0
        self._share = robot_data_share()
        self.client = pb.connect(pb.GUI if gui else pb.DIRECT)
        self._ik_client = pb.connect(pb.DIRECT)
        self._closed = False
        try:
            self._build()
        except Exception:
            self.close()
            raise

    # ----------------------------------------------------------------- construction
    def _build(self) -> None:
        c = self.client
        pb.resetSimulation(physicsClientId=c)
        pb.setGravity(0, 0, -9.81, physicsClientId=c)
        pb.setPhysicsEngineParameter(fixedTimeStep=DT, numSubSteps=0, physicsClientId=c)
        pb.configureDebugVisualizer(pb.COV_ENABLE_GUI, 0, physicsClientId=c)
        self.robot = _load_ur5(c, self._share)
        self.arm = _arm_info(c, self.robot)
        pb.changeDynamics(
            self.robot, self.arm.cup_link, contactStiffness=CUP_CONTACT_STIFFNESS,
            contactDamping=CUP_CONTACT_DAMPING, physicsClientId=c,
        )
        self._twin = _load_ur5(self._ik_client, self._share)
        self._ranges = self.arm.upper - self.arm.lower
        # pedestal (top flush with z = 0), table (top 5 mm below the belt), belt (top at z = 0)
        leg = 0.75
        self.pedestal = _static_box(c, (0.12, 0.12, leg / 2), (0, 0, -leg / 2), (0.3, 0.3, 0.32, 1))
        self.table = _static_box(
            c, (0.32, 0.55, (leg - 0.005) / 2), (0.52, 0, -0.005 - (leg - 0.005) / 2),
            (0.55, 0.42, 0.3, 1),
        )
        self.belt = _static_box(c, (0.26, 0.48, 0.0025), (0.52, 0, -0.0025), (0.12, 0.12, 0.12, 1))
        self.floor = _static_box(c, (2.0, 2.0, 0.01), (0, 0, -leg - 0.01), (0.8, 0.8, 0.8, 1))
        half = tuple(s / 2 for s in BOX_SIZE)
        col = pb.createCollisionShape(pb.GEOM_BOX, halfExtents=half, physicsClientId=c)
        self.boxes: list[int] = []
        for i in range(self.n_boxes):
            vis = pb.createVisualShape(
                pb.GEOM_BOX, halfExtents=half, rgbaColor=_BOX_COLOURS[i % 3], physicsClientId=c
            )
            body = pb.createMultiBody(BOX_MASS, col, vis, self.positions[i, 0], physicsClientId=c)
            pb.changeDynamics(body, -1, lateralFriction=0.8, physicsClientId=c)
            self.boxes.append(body)
        self._markers: list[int] = []
        self.held: int | None = None
        self._constraint: int | None = None
        self.home_q = self._home_configuration()
        self.reset()

    def _home_configuration(self) -> np.ndarray:
        self._set_twin(np.array(_REST_POSE))
        self.solve_ik(HOME, iterations=20, rest_pose=True)
        q = self.solve_ik(HOME, iterations=20)
        return q

    def reset(self, positions: np.ndarray | None = None) -> None:
        """Arm at home, suction off, boxes at frame 0; optionally new (N, T, 3) trajectories
        (same N) so one scene serves many episodes."""
        if positions is not None:
            positions = np.asarray(positions, dtype=float)
            if positions.shape[0] != self.n_boxes or positions.ndim != 3 or positions.shape[2] != 3:
                raise LadybotError(
                    f"scene has {self.n_boxes} boxes; trajectories must be ({self.n_boxes}, T, 3),"
                    f" got {positions.shape}"
                )
            if positions.shape[1] < 2 or not np.all(np.isfinite(positions)):
                raise LadybotError("trajectories need T >= 2 frames of finite numbers")
            self.positions = positions
            self.velocities = np.gradient(positions, DT, axis=1)
        self.release()
        for j, q in zip(self.arm.joints, self.home_q, strict=True):
            pb.resetJointState(self.robot, j, q, 0.0, physicsClientId=self.client)
        self._q_ref = self.home_q.copy()
        self._v_ref = np.zeros(6)
        self.command_joints(self.home_q)
        self.frame = 0
        self._drive_boxes(0)

    def close(self) -> None:
        """Disconnect both physics clients (idempotent)."""
        if self._closed:
            return
        self._closed = True
        for cl in (self.client, self._ik_client):
            if pb.isConnected(cl):
                pb.disconnect(physicsClientId=cl)

    def __enter__(self) -> Scene:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # ----------------------------------------------------------------- arm
    def joint_state(self) -> tuple[np.ndarray, np.ndarray]:
        """Arm joint positions (6,) [rad] and velocities (6,) [rad/s]."""
        states = pb.getJointStates(self.robot, self.arm.joints, physicsClientId=self.client)
        return np.array([s[0] for s in states]), np.array([s[1] for s in states])

    def cup_position(self) -> np.ndarray:
        """Cup-tip position (3,) [m]."""
        st = pb.getLinkState(
            self.robot, self.arm.cup_link, computeForwardKinematics=True,
            physicsClientId=self.client,
        )
        return np.array(st[4])

    def _set_twin(self, q: np.ndarray) -> None:
        for j, qj in zip(self.arm.joints, q, strict=True):
            pb.resetJointState(self._twin, j, float(qj), physicsClientId=self._ik_client)

    def _twin_cup(self) -> np.ndarray:
        st = pb.getLinkState(
            self._twin, self.arm.cup_link, computeForwardKinematics=True,
            physicsClientId=self._ik_client,
        )
        return np.array(st[4])

    def solve_ik(
        self, target: np.ndarray, iterations: int = 6, tolerance: float = 0.01,
        rest_pose: bool = False,
    ) -> np.ndarray:
        """Joint positions (6,) within the joint limits putting the cup tip at ``target`` (3,)
        with the tool pointing down, seeded from the twin's current configuration: up to
        ``iterations`` passes of PyBullet's damped least squares (10 steps each), re-seeded
        from the last solution and clipped to the limits, stopping once forward kinematics is
        within 0.5 mm. ``rest_pose`` adds the null-space pull towards an elbow-up rest pose
        (used once, for home; it leaves a ~1.5 mm residual, so it is not used per step).

        Raises SceneFault when the solution's forward kinematics misses by more than
        ``tolerance`` metres (out of reach).
        """
        target = np.asarray(target, dtype=float)
        extra = {}
        if rest_pose:
            extra = dict(
                lowerLimits=self.arm.lower.tolist(), upperLimits=self.arm.upper.tolist(),
                jointRanges=self._ranges.tolist(), restPoses=list(_REST_POSE),
            )
        q = None
        err = np.inf
        for _ in range(iterations):
            sol = pb.calculateInverseKinematics(
                self._twin, self.arm.cup_link, target.tolist(), TOOL_DOWN,
                maxNumIterations=10, residualThreshold=1e-5, physicsClientId=self._ik_client,
                **extra,
            )
            q = np.clip(np.array(sol[:6]), self.arm.lower, self.arm.upper)
            self._set_twin(q)
            err = float(np.linalg.norm(self._twin_cup() - target))
            if err < 5e-4:
                break
        if not np.isfinite(err) or err > tolerance:
            raise SceneFault(
                f"ik: cannot reach ({target[0]:.3f}, {target[1]:.3f}, {target[2]:.3f}), "
                f"miss {err * 1000:.1f} mm"
            )
        return q

    def command_joints(self, q: np.ndarray) -> None:
        """Set the joint goal (6,) [rad], clipped to the joint limits. Each :meth:`step`
        moves a speed/acceleration-limited reference towards it and the position motors
        (URDF efforts, velocity cap pi rad/s) track that reference."""
        self._q_goal = np.clip(np.asarray(q, dtype=float), self.arm.lower, self.arm.upper)

    def _drive_motors(self) -> None:
        self._q_ref, self._v_ref = joint_reference_step(
            self._q_ref, self._v_ref, self._q_goal, REFERENCE_SPEED, JOINT_ACCEL_LIMIT, DT
        )
        for j, qj, vj, f in zip(self.arm.joints, self._q_ref, self._v_ref, self.arm.effort,
                                strict=True):
            pb.setJointMotorControl2(
                self.robot, j, pb.POSITION_CONTROL, targetPosition=float(qj),
                targetVelocity=float(vj), force=float(f), maxVelocity=MOTOR_SPEED_CAP,
                positionGain=0.3, velocityGain=1.0, physicsClientId=self.client,
            )

    def command_position(self, target: np.ndarray) -> np.ndarray:
        """IK for the cup tip at ``target`` (3,) and command the motors; returns q (6,)."""
        q_now, _ = self.joint_state()
        self._set_twin(q_now)
        q = self.solve_ik(target)
        self.command_joints(q)
        return q

    # ----------------------------------------------------------------- boxes
    def _drive_boxes(self, frame: int) -> None:
        k = min(frame, self.positions.shape[1] - 1)
        moving = frame < self.positions.shape[1]
        for i, body in enumerate(self.boxes):
            if i == self.held:
                continue
            v = self.velocities[i, k] if moving else np.zeros(3)
            pb.resetBasePositionAndOrientation(
                body, self.positions[i, k].tolist(), (0, 0, 0, 1), physicsClientId=self.client
            )
            pb.resetBaseVelocity(body, v.tolist(), (0, 0, 0), physicsClientId=self.client)

    def box_positions(self) -> np.ndarray:
        """Simulated box centres (N, 3) [m]."""
        c = self.client
        return np.array(
            [pb.getBasePositionAndOrientation(b, physicsClientId=c)[0] for b in self.boxes]
        )

    # ----------------------------------------------------------------- suction
    def touching_boxes(self, tolerance: float = 0.002) -> list[int]:
        """Indices of boxes the cup touches (contact distance <= tolerance [m]), closest first.

        Every box is queried with ``getContactPoints`` on the cup link.
        """
        found: list[tuple[float, int]] = []
        for i, body in enumerate(self.boxes):
            pts = pb.getContactPoints(
                self.robot, body, linkIndexA=self.arm.cup_link, physicsClientId=self.client
            )
            if pts:
                d = min(p[8] for p in pts)
                if d <= tolerance:
                    found.append((d, i))
        return [i for _, i in sorted(found)]

    def suction_on(self) -> int | None:
        """Switch suction on: attach the box the cup touches (fixed constraint), if any.

        Returns the attached box index or None. No-op returning the held box if already on.
        """
        if self._constraint is not None:
            return self.held
        touching = self.touching_boxes()
        if not touching:
            return None
        i = touching[0]
        body = self.boxes[i]
        cup = pb.getLinkState(self.robot, self.arm.cup_link, physicsClientId=self.client)
        cup_pos, cup_orn = cup[0], cup[1]  # constraint frames are COM frames
        box_pos, box_orn = pb.getBasePositionAndOrientation(body, physicsClientId=self.client)
        inv_pos, inv_orn = pb.invertTransform(cup_pos, cup_orn)
        rel_pos, rel_orn = pb.multiplyTransforms(inv_pos, inv_orn, box_pos, box_orn)
        self._constraint = pb.createConstraint(
            self.robot, self.arm.cup_link, body, -1, pb.JOINT_FIXED, (0, 0, 0),
            rel_pos, (0, 0, 0), rel_orn, (0, 0, 0, 1), physicsClientId=self.client,
        )
        pb.changeConstraint(
            self._constraint, maxForce=SUCTION_MAX_FORCE, physicsClientId=self.client
        )
        self.held = i
        return i

    def release(self) -> None:
        """Switch suction off: remove the constraint; the box is left to the physics."""
        if self._constraint is not None:
            pb.removeConstraint(self._constraint, physicsClientId=self.client)
        self._constraint = None
        self.held = None

    @property
    def suction(self) -> bool:
        """Whether the suction holds a box."""
        return self._constraint is not None

    # ----------------------------------------------------------------- stepping
    def step(self) -> None:
        """Advance one frame: boxes (not held) to their trajectory, one physics step, checks.

        Raises SceneFault on NaN state or a box that left the workspace.
        """
        self._drive_boxes(self.frame)
        self._drive_motors()
        pb.stepSimulation(physicsClientId=self.client)
        self.frame += 1
        self.check()

    def check(self, margin: float = 0.08) -> None:
        """SceneFault if any state is NaN or a box is outside the workspace (+ margin [m])."""
        q, dq = self.joint_state()
        boxes = self.box_positions()
        if not (np.all(np.isfinite(q)) and np.all(np.isfinite(dq)) and np.all(np.isfinite(boxes))):
            raise SceneFault(f"physics: NaN state at frame {self.frame}")
        for i, p in enumerate(boxes):
            out_x = not WORKSPACE_X[0] - margin <= p[0] <= WORKSPACE_X[1] + margin
            out_y = not WORKSPACE_Y[0] - margin <= p[1] <= WORKSPACE_Y[1] + margin
            if out_x or out_y or p[2] < -0.05:
                raise SceneFault(
                    f"box {i} left the workspace at frame {self.frame}: "
                    f"({p[0]:.3f}, {p[1]:.3f}, {p[2]:.3f})"
                )

    # ----------------------------------------------------------------- rendering
    def set_markers(self, points: np.ndarray, radius: float = 0.012) -> None:
        """Show visual-only white spheres at ``points`` (M, 3) (no collision); M may vary."""
        points = np.asarray(points, dtype=float).reshape(-1, 3)
        while len(self._markers) < len(points):
            vis = pb.createVisualShape(
                pb.GEOM_SPHERE, radius=radius, rgbaColor=(1, 1, 1, 1), physicsClientId=self.client
            )
            self._markers.append(
                pb.createMultiBody(0.0, -1, vis, (0, 0, -5.0), physicsClientId=self.client)
            )
        for m, body in enumerate(self._markers):
            pos = points[m] if m < len(points) else (0.0, 0.0, -5.0)
            pb.resetBasePositionAndOrientation(
                body, [float(x) for x in pos], (0, 0, 0, 1), physicsClientId=self.client
            )

    def render(
        self,
        width: int = 320,
        height: int = 240,
        eye: tuple[float, float, float] = (1.25, 0.0, 0.75),
        target: tuple[float, float, float] = (0.45, 0.0, 0.0),
        fov: float = 50.0,
    ) -> np.ndarray:
        """Camera image (height, width, 3) uint8 from PyBullet's TinyRenderer (headless)."""
        if width < 1 or height < 1:
            raise LadybotError(f"image size must be positive, got {width}x{height}")
        view = pb.computeViewMatrix(eye, target, (0, 0, 1), physicsClientId=self.client)
        proj = pb.computeProjectionMatrixFOV(
            fov, width / height, 0.02, 5.0, physicsClientId=self.client
        )
        img = pb.getCameraImage(
            width, height, view, proj, renderer=pb.ER_TINY_RENDERER, physicsClientId=self.client
        )
        rgba = np.asarray(img[2], dtype=np.uint8).reshape(height, width, 4)
        return np.ascontiguousarray(rgba[:, :, :3])
