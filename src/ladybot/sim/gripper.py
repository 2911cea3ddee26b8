"""The suction cup: its link geometry, the contact query, attach and release (as Ravens' Suction).

The cup is a 5 cm cylinder of radius 2 cm fixed to the UR5's ``tool0``; its origin, the IK point,
is the cup tip. Its contact is compliant, like a suction cup's bellows. Suction on attaches the
box the cup touches with a fixed constraint of bounded force; suction off removes it.
"""

from __future__ import annotations

import pybullet as pb

CUP_RADIUS = 0.02
"""Suction cup radius [m]."""
CUP_LENGTH = 0.05
"""Suction cup length from ``tool0`` to the tip [m]."""
CUP_MASS = 0.05
"""Suction cup mass [kg]."""
SUCTION_MAX_FORCE = 60.0
"""Strength of the suction constraint [N]."""
CUP_CONTACT_STIFFNESS = 5000.0
CUP_CONTACT_DAMPING = 100.0
"""The cup's contact is compliant [N/m, N s/m], like a suction cup's bellows: a rigid cup
meeting a box that is driven along its trajectory kicks the wrist over 180 deg/s."""
CUP_LINK = "suction_cup"
"""Name of the cup link in the arm's URDF."""
TOUCH_TOLERANCE = 0.002
"""Contact distance under which the cup counts as touching a box [m]."""


def cup_urdf(parent: str = "tool0") -> str:
    """URDF text of the cup link and its fixed joint to ``parent`` (origin at the cup tip)."""
    return f"""
  <link name="{CUP_LINK}">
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
      <mass value="{CUP_MASS}"/>
      <origin xyz="0 0 {-CUP_LENGTH / 2}"/>
      <inertia ixx="1e-5" ixy="0" ixz="0" iyy="1e-5" iyz="0" izz="1e-5"/>
    </inertial>
  </link>
  <joint name="{parent}-{CUP_LINK}" type="fixed">
    <parent link="{parent}"/>
    <child link="{CUP_LINK}"/>
    <origin xyz="0 0 {CUP_LENGTH}" rpy="0 0 0"/>
  </joint>
"""


class SuctionGripper:
    """Suction on the cup link ``cup_link`` of body ``robot`` in ``client``.

    ``targets`` (box body ids, index = box number) is what the cup may attach; the scene fills
    it once the boxes exist. ``held`` is the attached box's index, None when nothing is held.
    """

    def __init__(self, client: int, robot: int, cup_link: int) -> None:
        self.client = client
        self.robot = robot
        self.cup_link = cup_link
        self.targets: list[int] = []
        self.held: int | None = None
        self._constraint: int | None = None
        pb.changeDynamics(
            robot, cup_link, contactStiffness=CUP_CONTACT_STIFFNESS,
            contactDamping=CUP_CONTACT_DAMPING, physicsClientId=client,
        )

    def touching(self, tolerance: float = TOUCH_TOLERANCE) -> list[int]:
        """Indices of boxes the cup touches (contact distance <= tolerance [m]), closest first.

        Every box is queried with ``getContactPoints`` on the cup link.
        """
        found: list[tuple[float, int]] = []
        for i, body in enumerate(self.targets):
            pts = pb.getContactPoints(
                self.robot, body, linkIndexA=self.cup_link, physicsClientId=self.client
            )
            if pts:
                d = min(p[8] for p in pts)
                if d <= tolerance:
                    found.append((d, i))
        return [i for _, i in sorted(found)]

    def activate(self) -> int | None:
        """Switch suction on: attach the box the cup touches (fixed constraint), if any.

        Returns the attached box index or None. No-op returning the held box if already on.
        """
        if self._constraint is not None:
            return self.held
        touching = self.touching()
        if not touching:
            return None
        i = touching[0]
        body = self.targets[i]
        c = self.client
        cup = pb.getLinkState(self.robot, self.cup_link, physicsClientId=c)
        cup_pos, cup_orn = cup[0], cup[1]  # constraint frames are COM frames
        box_pos, box_orn = pb.getBasePositionAndOrientation(body, physicsClientId=c)
        inv_pos, inv_orn = pb.invertTransform(cup_pos, cup_orn)
        rel_pos, rel_orn = pb.multiplyTransforms(inv_pos, inv_orn, box_pos, box_orn)
        self._constraint = pb.createConstraint(
            self.robot, self.cup_link, body, -1, pb.JOINT_FIXED, (0, 0, 0),
            rel_pos, (0, 0, 0), rel_orn, (0, 0, 0, 1), physicsClientId=c,
        )
        pb.changeConstraint(self._constraint, maxForce=SUCTION_MAX_FORCE, physicsClientId=c)
        self.held = i
        return i

    def release(self) -> None:
        """Switch suction off: remove the constraint; the box is left to the physics."""
        if self._constraint is not None:
            pb.removeConstraint(self._constraint, physicsClientId=self.client)
        self._constraint = None
        self.held = None

    @property
    def on(self) -> bool:
        """Whether the suction holds a box."""
        return self._constraint is not None
