"""The suction cup: its link geometry, the contact query, and a seal modelled on a real bellows cup.

The cup is a 5 cm cylinder of radius :data:`CUP_RADIUS` = 20 mm (a Ø40 mm cup) fixed to the
UR5's ``tool0``; its origin, the IK point, is the centre of the cup's face (the tip), its z axis
the cup axis, pointing out of the face.

**Source of the figures.** Typical catalogue figures of a Ø40 mm 1.5-fold NBR bellows cup
(vendors' sizing guides, e.g. Schmalz's and Piab's, give the theoretical holding force as
vacuum x suction area): at the -0.6 bar (60 kPa) working vacuum of an ejector, 60 kPa x pi
(0.02 m)^2 = 75 N (a Ø20 mm cup gives 18.8 N by the same formula). No single data sheet is
copied: each number below is that formula or a stated, typical assumption, and says which.

**Forming a seal** (suction on, :meth:`SuctionGripper.activate`): the cup must touch the box
(a contact within :data:`TOUCH_TOLERANCE`), its axis within :data:`SEAL_ANGLE` of the face
normal, and the face must lie under the lip: of :data:`DISC_POINTS` points spread evenly over
the cup's disc, a point is covered when its projection falls inside the box's top face and its
air gap to the face is at most :data:`LIP_BRIDGE` (what the soft lip folds over). The seal
forms only when the covered share, the seal quality q, is at least :data:`MIN_COVERAGE`. A
contact on the side wall, a cup whose centre lies past the face's edge by more than the
:data:`EDGE_MARGIN` that 70 % coverage allows, or a uniform gap of 1.5 mm never seals.

**Holding** (:meth:`SuctionGripper.apply`, every step): the cup is compliant, a spring-damper
between the cup tip and the sealed point of the box (axial :data:`AXIAL_STIFFNESS`, lateral
:data:`LATERAL_STIFFNESS`, tilt and twist :data:`ROTATION_STIFFNESS`, each damped near
critically), applied as a force and a torque on the box; the cup stops colliding with the box
it holds. Their reaction on the arm is left out: an explicit spring against the light wrist
links goes unstable at 240 Hz (the wrist's effective mass is a fifth of the box's), and the arm's
position servos hold the tip against loads of a few newtons anyway. The seal transmits what the spring carries, and it breaks
(:meth:`SuctionGripper.check_seal`, with the reason recorded) when, for quality q:

- the axial pull exceeds q x :data:`AXIAL_LIMIT` (a push never breaks it);
- the shear force (across the face) exceeds q x :data:`SHEAR_LIMIT`;
- the peel moment (about an axis in the face) exceeds q x :data:`PEEL_LIMIT`;

and on suction off.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pybullet as pb

from ladybot.sim import mat3
from ladybot.sim.world import BOX_MASS, BOX_SIZE, DT, GRAVITY

CUP_RADIUS = 0.02
"""Suction cup radius [m] (a Ø40 mm cup)."""
CUP_LENGTH = 0.05
"""Suction cup length from ``tool0`` to the tip [m]."""
CUP_MASS = 0.05
"""Suction cup mass [kg]."""
VACUUM = 60e3
"""Working vacuum [Pa]: -0.6 bar, the typical operating point of a vacuum ejector in catalogues."""
THEORETICAL_FORCE = VACUUM * math.pi * CUP_RADIUS**2
"""Theoretical holding force [N], vacuum x disc area: 75.4 N (the catalogues' formula)."""
POROUS_DERATING = 0.5
"""Share of the theoretical force held on a cardboard face (assumed: cardboard is porous and
its print uneven, for which vendors advise derating; half is a typical figure, not a measured one)."""
AXIAL_LIMIT = POROUS_DERATING * THEORETICAL_FORCE
"""Largest axial pull of a full-quality seal [N]: 37.7 N (the box weighs 1.83 N)."""
FRICTION = 0.5
"""Friction coefficient of the NBR lip on the face (typical dry-surface value of sizing guides)."""
SHEAR_LIMIT = FRICTION * AXIAL_LIMIT
"""Largest force across the face of a full-quality seal [N]: lip friction x the held force, 18.8 N."""
PEEL_LIMIT = AXIAL_LIMIT * CUP_RADIUS
"""Largest peel moment of a full-quality seal [N m]: the held force about the lip's far edge,
37.7 N x 0.02 m = 0.75 N m (the lip lifts on one side once the moment passes it)."""
MIN_COVERAGE = 0.70
"""Least share of the cup's disc over the face, with no gap the lip cannot bridge, for a seal."""
LIP_BRIDGE = 0.001
"""Largest air gap [m] between the lip and the face that still seals (assumed: the soft lip of a
bellows cup folds over about 1 mm; a catalogue gives no figure)."""
EDGE_MARGIN = 0.0064
"""How far inside the face's edge the cup centre must lie [m] for 70 % of the disc to cover a
straight edge (the circular segment beyond the edge is 30 % of the disc at 0.32 r)."""
SEAL_ANGLE = math.radians(20.0)
"""Largest angle between the cup axis and the face normal for a seal [rad] (the bellows'
angle compensation; the lip-gap rule above is the stricter one past a few degrees)."""
AXIAL_STIFFNESS = 4000.0
"""Axial stiffness of the bellows [N/m] (assumed, typical order: a Ø40 bellows compresses some
mm under tens of N): the held box sags 0.46 mm under its weight."""
LATERAL_STIFFNESS = 2000.0
"""Lateral stiffness of the bellows [N/m] (assumed: about half the axial one)."""
ROTATION_STIFFNESS = 3.0
"""Tilt and twist stiffness [N m/rad] (assumed): the box tilts ~14 deg at the peel limit, inside
the ~15-20 deg angle compensation catalogues give for bellows cups."""
DAMPING_RATIO = 0.7
"""Damping of each spring, as a share of its critical damping with the box's mass or inertia."""
CUP_LINK = "suction_cup"
"""Name of the cup link in the arm's URDF."""
TOUCH_TOLERANCE = 0.002
"""Contact distance under which the cup counts as touching a box [m]."""
TOUCH_RANGE = 0.15
"""Cup-tip to box-centre distance [m] beyond which the cup cannot touch a box, so the contact
query is skipped: every point of the cup lies within 0.054 m of its tip, every point of a box
within 0.073 m of its centre, plus :data:`TOUCH_TOLERANCE` (0.129 m), rounded up."""
_HALF = np.asarray(BOX_SIZE, dtype=float) / 2


def _disc_points(n: int = 41) -> np.ndarray:
    """(P, 2) points of an n x n square grid over [-1, 1]^2 that lie in the unit disc (each
    stands for the same area)."""
    g = np.linspace(-1.0, 1.0, n)
    x, y = np.meshgrid(g, g)
    keep = x**2 + y**2 <= 1.0
    return np.stack([x[keep], y[keep]], axis=1)


DISC = _disc_points() * CUP_RADIUS
"""(P, 2) sample points of the cup's disc in the cup frame [m] (the 1253 points of a 41 x 41 grid, 1 mm apart, in the disc)."""
DISC_POINTS = len(DISC)


def coverage(tip: np.ndarray, rot: np.ndarray, box_pos: np.ndarray, box_rot: np.ndarray,
             half: np.ndarray = _HALF) -> tuple[float, float, float]:
    """(quality, centre gap [m], angle [rad]) of the cup at ``tip`` (3,) with rotation ``rot``
    (3, 3) over the face of a box (centre ``box_pos``, rotation ``box_rot``, half extents
    ``half``) that faces the cup: the share of the disc's points over the face within the lip's
    bridge, the gap at the cup centre, and the angle between the cup axis and the face normal."""
    axis = rot[:, 2]
    local_axis = box_rot.T @ axis
    k = int(np.argmax(np.abs(local_axis)))
    sign = -math.copysign(1.0, float(local_axis[k]))  # the face whose outward normal opposes the axis
    normal_local = np.zeros(3)
    normal_local[k] = sign
    angle = math.acos(min(1.0, abs(float(local_axis[k]))))
    pts = tip + DISC @ rot[:, :2].T  # (P, 3) world points of the disc
    local = (pts - box_pos) @ box_rot  # in the box frame
    gap = sign * local[:, k] - half[k]  # height above the face plane (< 0: pressed into it)
    inplane = [j for j in range(3) if j != k]
    inside = np.all(np.abs(local[:, inplane]) <= half[inplane], axis=1)
    covered = inside & (gap <= LIP_BRIDGE)
    centre_gap = float(sign * ((tip - box_pos) @ box_rot)[k] - half[k])
    return float(covered.mean()), centre_gap, angle


@dataclass(frozen=True)
class Hold:
    """A seal's constants for :meth:`SuctionGripper.apply`, as floats: the sealed point (box
    frame), N = [p]x^T I^-1 [p]x (row-major, box frame) and the transposed ``rel_rot``."""

    point: tuple[float, float, float]
    n: tuple[float, ...]
    rel_rot_t: tuple[float, ...]

    @classmethod
    def of(cls, point: np.ndarray, rel_rot: np.ndarray, inertia: np.ndarray) -> Hold:
        """The constants of a seal at ``point`` (3,) with ``rel_rot`` (3, 3) on a box of
        principal moments ``inertia`` (3,)."""
        p = np.asarray(point, dtype=float)
        skew = np.array([[0.0, -p[2], p[1]], [p[2], 0.0, -p[0]], [-p[1], p[0], 0.0]])
        n = skew.T @ np.diag(1.0 / np.asarray(inertia, dtype=float)) @ skew
        return cls(tuple(p.tolist()), tuple(n.ravel().tolist()), tuple(np.asarray(rel_rot).T.ravel().tolist()))


@dataclass
class Seal:
    """A formed seal: box index and body, its quality q, the sealed point in the box frame
    (3,) and the box's rotation in the cup frame at sealing (3, 3); ``loads``: the last step's
    axial pull [N] (> 0 pulls the box off), shear [N] and peel moment [N m]; ``hold``: the
    constants :meth:`SuctionGripper.apply` uses (None: derived from the above on first use)."""

    index: int
    body: int
    quality: float
    point: np.ndarray
    rel_rot: np.ndarray
    loads: tuple[float, float, float] = (0.0, 0.0, 0.0)
    hold: Hold | None = None

    def limits(self) -> tuple[float, float, float]:
        """(axial, shear, peel) limits of this seal: the full-quality ones x q."""
        q = self.quality
        return q * AXIAL_LIMIT, q * SHEAR_LIMIT, q * PEEL_LIMIT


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
    it once the boxes exist. ``held`` is the attached box's index, None when nothing is held;
    ``seal`` the :class:`Seal` (None when off); ``broke`` why the last seal broke.
    """

    def __init__(self, client: int, robot: int, cup_link: int, box_mass: float = BOX_MASS) -> None:
        self.client = client
        self.robot = robot
        self.cup_link = cup_link
        self.targets: list[int] = []
        self.broke: str | None = None
        self.seal: Seal | None = None
        size2 = np.asarray(BOX_SIZE, dtype=float) ** 2
        self._mass = float(box_mass)
        self._inertia = box_mass * (size2.sum() - size2) / 12.0  # the box's principal moments [kg m^2]
        k = np.array([LATERAL_STIFFNESS, LATERAL_STIFFNESS, AXIAL_STIFFNESS])
        self._k, self._d = k, 2 * DAMPING_RATIO * np.sqrt(k * box_mass)
        self._d_rot = 2 * DAMPING_RATIO * math.sqrt(ROTATION_STIFFNESS * float(self._inertia.min()))
        # apply()'s per-step constants as floats: the stiffness, the implicit damping d + dt k,
        # and the diagonal torque gains 1 / (1 + dt (d + dt k) / I) of the box frame
        self._k_t = tuple(self._k.tolist())
        self._dk_t = tuple((self._d + DT * self._k).tolist())
        self._dk_rot = self._d_rot + DT * ROTATION_STIFFNESS
        self._rot_gain = tuple((1.0 / (1.0 + DT * self._dk_rot / self._inertia)).tolist())

    @property
    def held(self) -> int | None:
        """The held box's index (None if none)."""
        return None if self.seal is None else self.seal.index

    def cup_frame(self) -> tuple[np.ndarray, np.ndarray]:
        """Cup-tip position (3,) [m] and rotation matrix (3, 3) (columns: cup x, y, axis)."""
        st = pb.getLinkState(self.robot, self.cup_link, computeForwardKinematics=True,
                             physicsClientId=self.client)
        rot = np.array(pb.getMatrixFromQuaternion(st[5])).reshape(3, 3)
        return np.array(st[4]), rot

    def _box_state(self, body: int) -> tuple[np.ndarray, np.ndarray]:
        pos, orn = pb.getBasePositionAndOrientation(body, physicsClientId=self.client)
        return np.array(pos), np.array(pb.getMatrixFromQuaternion(orn)).reshape(3, 3)

    def seal_quality(self, i: int) -> float:
        """The seal quality q the cup would have on box ``i`` now (0 if the face is not under the
        lip: see the module docstring); a seal needs q >= :data:`MIN_COVERAGE`."""
        tip, rot = self.cup_frame()
        pos, box_rot = self._box_state(self.targets[i])
        q, _, angle = coverage(tip, rot, pos, box_rot)
        return q if angle <= SEAL_ANGLE else 0.0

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
        """Suction on: seal on the closest touching box whose face lies under the lip (quality
        >= :data:`MIN_COVERAGE`). Returns the held box index or None. No-op returning the held
        box if already sealed."""
        if self.seal is not None:
            return self.held
        for i in self.touching():
            q = self.seal_quality(i)
            if q >= MIN_COVERAGE:
                break
        else:
            return None
        body = self.targets[i]
        tip, rot = self.cup_frame()
        pos, box_rot = self._box_state(body)
        point, rel_rot = box_rot.T @ (tip - pos), rot.T @ box_rot
        self.seal = Seal(i, body, q, point, rel_rot, hold=Hold.of(point, rel_rot, self._inertia))
        # the held box hangs on the spring alone: a rigid contact with the lip would fight it
        pb.setCollisionFilterPair(self.robot, body, self.cup_link, -1, 0, physicsClientId=self.client)
        self.broke = None
        return i

    def apply(self) -> None:
        """Before a physics step: the cup's spring-damper forces on the held box, and the loads
        they put on the seal (``seal.loads``).

        The springs are integrated implicitly over the step (the force is the one that the
        step's end state implies, gravity included, solved with the box's inverse mass at the
        sealed point), so a seal far from the box's centre, where that mass is small, stays
        stable at 240 Hz, and a box at rest sags exactly weight / stiffness.

        Worked in the cup frame on plain floats (:mod:`ladybot.sim.mat3`): the springs are
        diagonal there, and the inverse mass at the sealed point p (box frame) is
        1/m + B N B^T with the box rotation B and N = [p]x^T I^-1 [p]x fixed at sealing, so the
        force is R (1 + dt D M')^-1 (K e + D rate) with M' its cup-frame form; the torque's
        system is diagonal in the box frame (the same equations as a world-frame solve with
        numpy, to rounding: tests/test_gripper.py checks it)."""
        seal = self.seal
        if seal is None:
            return
        c, dt = self.client, DT
        st = pb.getLinkState(self.robot, self.cup_link, computeLinkVelocity=1, computeForwardKinematics=True,
                             physicsClientId=c)
        tip, rot, w_cup = st[4], pb.getMatrixFromQuaternion(st[5]), st[7]
        com, v_link = st[0], st[6]
        pos, orn = pb.getBasePositionAndOrientation(seal.body, physicsClientId=c)
        box_rot = pb.getMatrixFromQuaternion(orn)
        v, w = pb.getBaseVelocity(seal.body, physicsClientId=c)
        h = seal.hold
        if h is None:
            h = seal.hold = Hold.of(seal.point, seal.rel_rot, self._inertia)
        r = mat3.mv(box_rot, h.point)
        point = (pos[0] + r[0], pos[1] + r[1], pos[2] + r[2])
        wr = mat3.cross(w, r)
        wt = mat3.cross(w_cup, (tip[0] - com[0], tip[1] - com[1], tip[2] - com[2]))
        g = dt * GRAVITY  # gravity's share of the step's end velocity
        rate = mat3.mtv(rot, (v[0] + wr[0] - v_link[0] - wt[0], v[1] + wr[1] - v_link[1] - wt[1],
                              v[2] + wr[2] - v_link[2] - wt[2] + g))
        e = mat3.mtv(rot, (point[0] - tip[0], point[1] - tip[1], point[2] - tip[2]))
        cb = mat3.mtm(rot, box_rot)  # the box's rotation in the cup frame
        m = mat3.mmt(mat3.mm(cb, h.n), cb)  # the rotational share of the cup-frame inverse mass
        (k0, k1, k2), (d0, d1, d2), im = self._k_t, self._dk_t, 1.0 / self._mass
        a = (1.0 + dt * d0 * (m[0] + im), dt * d0 * m[1], dt * d0 * m[2],
             dt * d1 * m[3], 1.0 + dt * d1 * (m[4] + im), dt * d1 * m[5],
             dt * d2 * m[6], dt * d2 * m[7], 1.0 + dt * d2 * (m[8] + im))
        fc = mat3.solve(a, (-(k0 * e[0] + d0 * rate[0]), -(k1 * e[1] + d1 * rate[1]), -(k2 * e[2] + d2 * rate[2])))
        force = mat3.mv(rot, fc)
        kr, dr = ROTATION_STIFFNESS, self._dk_rot
        tilt = mat3.rotvec(mat3.mmt(mat3.mm(box_rot, h.rel_rot_t), rot))
        y = mat3.mtv(box_rot, (kr * tilt[0] + dr * (w[0] - w_cup[0]), kr * tilt[1] + dr * (w[1] - w_cup[1]),
                               kr * tilt[2] + dr * (w[2] - w_cup[2])))
        s0, s1, s2 = self._rot_gain
        torque = mat3.mv(box_rot, (-s0 * y[0], -s1 * y[1], -s2 * y[2]))
        pb.applyExternalForce(seal.body, -1, force, point, pb.WORLD_FRAME, physicsClientId=c)
        pb.applyExternalTorque(seal.body, -1, torque, pb.WORLD_FRAME, physicsClientId=c)
        tc = mat3.mtv(rot, torque)
        seal.loads = (-fc[2], math.hypot(fc[0], fc[1]), math.hypot(tc[0], tc[1]))

    def check_seal(self, frame: int) -> str | None:
        """After a physics step: break the seal if the step's axial pull, shear or peel moment
        passed its limit; returns why it broke (None if it holds or is off)."""
        seal = self.seal
        if seal is None:
            return None
        why = None
        for name, load, limit, unit in zip(("axial pull", "shear", "peel moment"), seal.loads, seal.limits(),
                                           ("N", "N", "N m")):
            if load > limit:
                why = (f"seal on box {seal.index} broke at frame {frame}: {name} {load:.2f} {unit} > "
                       f"{limit:.2f} {unit} (quality {seal.quality:.2f})")
                break
        if why is not None:
            self.release()
            self.broke = why
        return why

    def release(self) -> None:
        """Switch suction off: the box is left to the physics."""
        if self.seal is not None:
            pb.setCollisionFilterPair(self.robot, self.seal.body, self.cup_link, -1, 1, physicsClientId=self.client)
        self.seal = None

    @property
    def on(self) -> bool:
        """Whether the suction holds a box."""
        return self.seal is not None
