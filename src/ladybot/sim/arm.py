"""The UR5 arm: loading (with the suction cup link), joint info, IK, the limited joint reference.

The UR5 comes from ``example-robot-data`` (``ur5_joint_limited_robot.urdf``: every joint within
[-pi, pi], inside the real arm's +-2 pi), with the suction cup link (``ladybot.sim.gripper``)
added at ``tool0``. Joints are driven by position motors with the URDF efforts and a velocity
cap of pi rad/s (the datasheet's 180 deg/s), tracking a joint reference that moves towards the
IK goal at most 0.95 pi rad/s and 40 rad/s^2. Inverse kinematics runs on a kinematic twin of the
arm in a second, private physics client, so the check that IK reached the point (forward
kinematics of the solution) never disturbs the simulated arm.
"""

from __future__ import annotations

import importlib.metadata
import math
import tempfile
from pathlib import Path

import numpy as np
import pybullet as pb

from ladybot.errors import LadybotError
from ladybot.sim.checks import SceneFault
from ladybot.sim.controller import joint_reference_step
from ladybot.sim.gripper import CUP_LINK, cup_urdf
from ladybot.sim.world import DT, disconnect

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
POSITION_GAIN = 0.3
VELOCITY_GAIN = 1.0
"""PyBullet position-motor gains (dimensionless)."""
TOOL_DOWN = (1.0, 0.0, 0.0, 0.0)
"""Quaternion (x, y, z, w) of the cup frame with its z axis pointing down (world -z)."""
HOME = np.array([0.45, 0.0, 0.30])
"""Cup-tip home position above the workspace [m]."""
REST_POSE = (0.0, -1.9, 1.9, -1.57, -1.57, 0.0)
"""Elbow-up rest pose [rad] that seeds the home configuration."""
_URDF_REL = "example-robot-data/robots/ur_description/urdf/ur5_joint_limited_robot.urdf"


def robot_data_share() -> Path:
    """The ``share`` directory of the installed ``example-robot-data`` (holds its URDFs)."""
    dist = importlib.metadata.distribution("example-robot-data")
    share = Path(str(dist.locate_file("cmeel.prefix/share")))
    if not (share / _URDF_REL).is_file():
        raise LadybotError(f"example-robot-data is installed but {_URDF_REL} is missing in {share}")
    return share


def ur5_with_cup_urdf(share: Path) -> str:
    """The UR5 URDF text with the suction cup link fixed to ``tool0`` (origin at the cup tip)."""
    # package:// paths made absolute: the edited copy lives outside the package tree
    text = (share / _URDF_REL).read_text().replace("package://", f"{share.as_posix()}/")
    idx = text.rfind("</robot>")
    if idx < 0:
        raise LadybotError("UR5 URDF has no closing </robot> tag")
    return text[:idx] + cup_urdf("tool0") + "</robot>" + text[idx + len("</robot>") :]


def load_ur5(client: int, share: Path) -> int:
    """Load the UR5 with its cup, fixed at the origin, into ``client``; returns the body id."""
    pb.setAdditionalSearchPath(str(share), physicsClientId=client)
    with tempfile.TemporaryDirectory(prefix="ladybot-ur5-") as tmp:
        path = Path(tmp) / "ur5_suction.urdf"
        path.write_text(ur5_with_cup_urdf(share))
        return pb.loadURDF(str(path), [0, 0, 0], useFixedBase=True, physicsClientId=client)


class UR5Arm:
    """The simulated UR5 in ``client`` and its kinematic twin (for IK) in a private client.

    joints: the 6 revolute joint indices; lower, upper, effort (6,): URDF limits [rad] and
    efforts [N m]; cup_link: the cup's link index; home_q (6,): the home configuration.
    """

    def __init__(self, client: int) -> None:
        self.client = client
        self._share = robot_data_share()
        self._ik_client = pb.connect(pb.DIRECT)
        try:
            self.robot = load_ur5(client, self._share)
            self._read_joints()
        except Exception:
            disconnect(self._ik_client)
            raise

    def _read_joints(self) -> None:
        joints, lower, upper, effort, cup = [], [], [], [], -1
        for j in range(pb.getNumJoints(self.robot, physicsClientId=self.client)):
            info = pb.getJointInfo(self.robot, j, physicsClientId=self.client)
            if info[2] == pb.JOINT_REVOLUTE:
                joints.append(j)
                lower.append(info[8])
                upper.append(info[9])
                effort.append(info[10])
            if info[12].decode() == CUP_LINK:
                cup = j
        if len(joints) != 6 or cup < 0:
            raise LadybotError("UR5 URDF did not load as 6 revolute joints plus a suction cup")
        self.joints = tuple(joints)
        self.lower, self.upper, self.effort = np.array(lower), np.array(upper), np.array(effort)
        self.cup_link = cup
        self._ranges = self.upper - self.lower

    def load_twin(self) -> None:
        """Load the kinematic twin and compute the home configuration."""
        self._twin = load_ur5(self._ik_client, self._share)

    def compute_home(self) -> np.ndarray:
        """Home configuration (6,): IK for :data:`HOME` from the elbow-up rest pose."""
        self.set_twin(np.array(REST_POSE))
        self.solve_ik(HOME, iterations=20, rest_pose=True)
        self.home_q = self.solve_ik(HOME, iterations=20)
        return self.home_q

    def close(self) -> None:
        """Disconnect the IK client (the main client belongs to the scene)."""
        disconnect(self._ik_client)

    # ----------------------------------------------------------------- state
    def joint_state(self) -> tuple[np.ndarray, np.ndarray]:
        """Arm joint positions (6,) [rad] and velocities (6,) [rad/s]."""
        states = pb.getJointStates(self.robot, self.joints, physicsClientId=self.client)
        return np.array([s[0] for s in states]), np.array([s[1] for s in states])

    def cup_position(self) -> np.ndarray:
        """Cup-tip position (3,) [m]."""
        st = pb.getLinkState(
            self.robot, self.cup_link, computeForwardKinematics=True, physicsClientId=self.client
        )
        return np.array(st[4])

    def reset_joints(self, q: np.ndarray) -> None:
        """Teleport the arm to ``q`` (6,) at rest; the reference and the goal restart there."""
        for j, qj in zip(self.joints, q, strict=True):
            pb.resetJointState(self.robot, j, qj, 0.0, physicsClientId=self.client)
        self._q_ref = np.array(q, dtype=float)
        self._v_ref = np.zeros(6)
        self.command_joints(q)

    # ----------------------------------------------------------------- IK
    def set_twin(self, q: np.ndarray) -> None:
        """Put the twin at ``q`` (6,) [rad] (seed of the next IK)."""
        for j, qj in zip(self.joints, q, strict=True):
            pb.resetJointState(self._twin, j, float(qj), physicsClientId=self._ik_client)

    def _twin_cup(self) -> np.ndarray:
        st = pb.getLinkState(
            self._twin, self.cup_link, computeForwardKinematics=True, physicsClientId=self._ik_client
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
                lowerLimits=self.lower.tolist(), upperLimits=self.upper.tolist(),
                jointRanges=self._ranges.tolist(), restPoses=list(REST_POSE),
            )
        q = None
        err = np.inf
        for _ in range(iterations):
            sol = pb.calculateInverseKinematics(
                self._twin, self.cup_link, target.tolist(), TOOL_DOWN,
                maxNumIterations=10, residualThreshold=1e-5, physicsClientId=self._ik_client,
                **extra,
            )
            q = np.clip(np.array(sol[:6]), self.lower, self.upper)
            self.set_twin(q)
            err = float(np.linalg.norm(self._twin_cup() - target))
            if err < 5e-4:
                break
        if not np.isfinite(err) or err > tolerance:
            raise SceneFault(
                f"ik: cannot reach ({target[0]:.3f}, {target[1]:.3f}, {target[2]:.3f}), "
                f"miss {err * 1000:.1f} mm"
            )
        return q

    # ----------------------------------------------------------------- motors
    def command_joints(self, q: np.ndarray) -> None:
        """Set the joint goal (6,) [rad], clipped to the joint limits. Each :meth:`drive`
        moves a speed/acceleration-limited reference towards it and the position motors
        (URDF efforts, velocity cap pi rad/s) track that reference."""
        self._q_goal = np.clip(np.asarray(q, dtype=float), self.lower, self.upper)

    def command_position(self, target: np.ndarray) -> np.ndarray:
        """IK for the cup tip at ``target`` (3,) seeded from the arm's state; sets the joint
        goal and returns it (6,). Raises SceneFault when out of reach."""
        q_now, _ = self.joint_state()
        self.set_twin(q_now)
        q = self.solve_ik(target)
        self.command_joints(q)
        return q

    def drive(self) -> None:
        """Advance the joint reference one step and hand it to the position motors."""
        self._q_ref, self._v_ref = joint_reference_step(
            self._q_ref, self._v_ref, self._q_goal, REFERENCE_SPEED, JOINT_ACCEL_LIMIT, DT
        )
        for j, qj, vj, f in zip(self.joints, self._q_ref, self._v_ref, self.effort, strict=True):
            pb.setJointMotorControl2(
                self.robot, j, pb.POSITION_CONTROL, targetPosition=float(qj),
                targetVelocity=float(vj), force=float(f), maxVelocity=MOTOR_SPEED_CAP,
                positionGain=POSITION_GAIN, velocityGain=VELOCITY_GAIN, physicsClientId=self.client,
            )
