"""The suction cup: its link geometry, the contact query, the seal (as Ravens' Suction, stricter).

The cup is a rigid 5 cm cylinder of radius 2 cm fixed to the UR5's ``tool0``; its origin, the IK
point, is the centre of the cup's face (the tip), its z axis the cup axis, pointing out of the
face. With suction on, a seal forms only through the face: a contact point of the cup with a box
that lies on the face (within :data:`FACE_TOLERANCE` of its plane, inside its disc of radius
:data:`CUP_RADIUS` + :data:`FACE_TOLERANCE`) and whose normal is within :data:`SEAL_ANGLE` of the cup axis. A side-wall
contact never seals. The seal is a fixed constraint (the cup stops colliding with the box it
holds); it breaks when the force it transmits along the cup axis (a pull, not a push) exceeds
:data:`SEAL_FORCE` or the sealed face tilts more than :data:`SEAL_TILT` against the cup face,
and on suction off.
"""

from __future__ import annotations

import math

import numpy as np
import pybullet as pb

CUP_RADIUS = 0.02
"""Suction cup radius [m]."""
CUP_LENGTH = 0.05
"""Suction cup length from ``tool0`` to the tip [m]."""
CUP_MASS = 0.05
"""Suction cup mass [kg]."""
SEAL_FORCE = 40.0
"""Largest force the seal holds [N]: a 2 cm cup at 60 kPa vacuum holds 75 N ideally
(pi 0.02^2 m^2 x 60 kPa); derated by half for leakage over a cardboard face. The box weighs 1.8 N."""
SEAL_TILT = math.radians(15.0)
"""Largest tilt of the sealed face against the cup face before the lip opens [rad]."""
SEAL_ANGLE = math.radians(20.0)
"""Largest angle between a contact normal and the cup axis for the face to seal [rad]."""
FACE_TOLERANCE = 0.002
"""Distance of a contact point from the face plane, and beyond the disc's radius, for it to lie
on the face [m]: Bullet reports a flat face's contacts at its rim, up to ~2 mm outside it (its
collision margin), so a disc of exactly CUP_RADIUS misses most face-on contacts."""
SEAL_CONSTRAINT_FORCE = 2.0 * SEAL_FORCE
"""Force limit of the seal constraint itself [N]: above the seal force, so that the seal
breaks by the rule above, not by the solver giving way."""
CUP_LINK = "suction_cup"
"""Name of the cup link in the arm's URDF."""
TOUCH_TOLERANCE = 0.002
"""Contact distance under which the cup counts as touching a box [m]."""
TOUCH_RANGE = 0.15
"""Cup-tip to box-centre distance [m] beyond which the cup cannot touch a box, so the contact
query is skipped: every point of the cup lies within 0.054 m of its tip, every point of a box
within 0.073 m of its centre, plus :data:`TOUCH_TOLERANCE` (0.129 m), rounded up."""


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
        self.broke: str | None = None
        self._constraint: int | None = None
        self._face_normal: np.ndarray | None = None  # sealed face's normal in the box frame

    def cup_frame(self) -> tuple[np.ndarray, np.ndarray]:
        """Cup-tip position (3,) [m] and rotation matrix (3, 3) (columns: cup x, y, axis)."""
        st = pb.getLinkState(self.robot, self.cup_link, computeForwardKinematics=True,
                             physicsClientId=self.client)
        rot = np.array(pb.getMatrixFromQuaternion(st[5])).reshape(3, 3)
        return np.array(st[4]), rot

    def face_contacts(self, i: int) -> list[tuple]:
        """Contact points of the cup with box ``i`` that can seal (see the module docstring)."""
        tip, rot = self.cup_frame()
        axis = rot[:, 2]
        out = []
        for p in pb.getContactPoints(self.robot, self.targets[i], linkIndexA=self.cup_link,
                                     physicsClientId=self.client):
            if p[8] > TOUCH_TOLERANCE:
                continue
            local = rot.T @ (np.array(p[5]) - tip)
            normal = np.array(p[7])  # on the box, pointing from the box to the cup
            on_face = (abs(local[2]) <= FACE_TOLERANCE
                       and math.hypot(local[0], local[1]) <= CUP_RADIUS + FACE_TOLERANCE)
            if on_face and float(-normal @ axis) >= math.cos(SEAL_ANGLE):
                out.append(p)
        return out

    def touching(
        self, tolerance: float = TOUCH_TOLERANCE, cup: np.ndarray | None = None,
        boxes: np.ndarray | None = None,
    ) -> list[int]:
        """Indices of boxes the cup touches (contact distance <= tolerance [m]), closest first.

        Each box is queried with ``getContactPoints`` on the cup link; given the cup tip ``cup``
        (3,) and the box centres ``boxes`` (N, 3) [m] of the current state, boxes farther than
        :data:`TOUCH_RANGE` are skipped (they cannot touch; same answer, fewer queries).
        """
        found: list[tuple[float, int]] = []
        near = None
        if cup is not None and boxes is not None and tolerance <= TOUCH_TOLERANCE:
            cx, cy, cz = cup.tolist()
            r2 = TOUCH_RANGE * TOUCH_RANGE
            near = [(x - cx) ** 2 + (y - cy) ** 2 + (z - cz) ** 2 <= r2 for x, y, z in boxes.tolist()]
        for i, body in enumerate(self.targets):
            if near is not None and not near[i]:
                continue
            pts = pb.getContactPoints(
                self.robot, body, linkIndexA=self.cup_link, physicsClientId=self.client
            )
            if pts:
                d = min(p[8] for p in pts)
                if d <= tolerance:
                    found.append((d, i))
        return [i for _, i in sorted(found)]

    def activate(self) -> int | None:
        """Suction on: seal on the closest touching box whose contact is through the cup face.

        Returns the held box index or None. No-op returning the held box if already sealed.
        """
        if self._constraint is not None:
            return self.held
        sealing = [i for i in self.touching() if self.face_contacts(i)]
        if not sealing:
            return None
        i = sealing[0]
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
        pb.changeConstraint(self._constraint, maxForce=SEAL_CONSTRAINT_FORCE, physicsClientId=c)
        # the sealed box rests against the lip through the constraint alone: a rigid contact
        # fighting the constraint over the contact's penetration would load the seal
        pb.setCollisionFilterPair(self.robot, body, self.cup_link, -1, 0, physicsClientId=c)
        # the sealed face's normal in the box frame: the cup axis reversed
        _, rot = self.cup_frame()
        box_rot = np.array(pb.getMatrixFromQuaternion(box_orn)).reshape(3, 3)
        self._face_normal = box_rot.T @ (-rot[:, 2])
        self.held = i
        self.broke = None
        return i

    def check_seal(self, frame: int) -> str | None:
        """After a physics step: break the seal if it pulled more than :data:`SEAL_FORCE` or
        tilted more than :data:`SEAL_TILT`; returns why it broke (None if it holds or is off)."""
        if self._constraint is None:
            return None
        c = self.client
        state = pb.getConstraintState(self._constraint, physicsClientId=c)
        _, rot = self.cup_frame()
        # the constraint's force along the cup axis: > 0 pulls the box off the face (pressing
        # the box against the face, < 0, never breaks a seal)
        force = float(np.asarray(state[:3]) @ rot[:, 2])
        _, box_orn = pb.getBasePositionAndOrientation(self.targets[self.held], physicsClientId=c)
        box_rot = np.array(pb.getMatrixFromQuaternion(box_orn)).reshape(3, 3)
        tilt = math.acos(min(max(float((box_rot @ self._face_normal) @ -rot[:, 2]), -1.0), 1.0))  # np.clip's value
        why = None
        if force > SEAL_FORCE:
            why = f"seal on box {self.held} broke at frame {frame}: pull {force:.0f} N > {SEAL_FORCE:.0f} N"
        elif tilt > SEAL_TILT:
            why = (f"seal on box {self.held} broke at frame {frame}: tilt {math.degrees(tilt):.0f} deg > "
                   f"{math.degrees(SEAL_TILT):.0f} deg")
        if why is not None:
            self.release()
            self.broke = why
        return why

    def release(self) -> None:
        """Switch suction off: remove the constraint; the box is left to the physics."""
        if self._constraint is not None:
            pb.removeConstraint(self._constraint, physicsClientId=self.client)
            pb.setCollisionFilterPair(self.robot, self.targets[self.held], self.cup_link, -1, 1,
                                      physicsClientId=self.client)
        self._constraint = None
        self._face_normal = None
        self.held = None

    @property
    def on(self) -> bool:
        """Whether the suction holds a box."""
        return self._constraint is not None
