"""The boxes: dynamic bodies moved by physics along (N, T, 3) trajectories.

After :meth:`Boxes.reset` (the only moment a box is placed by hand, at its trajectory's frame 0
with the trajectory's velocity), every box moves by contact forces alone:

- a box whose path is a straight line rides the **belt**: its lane of the belt is a 5 mm
  plate of the box's footprint under it (the belt's surface there), moved along the path by a
  fixed constraint of at most :data:`BELT_FORCE` (the belt's motor), carrying the box by
  friction. The box does not collide with the static belt and table while it rides; the belt
  keeps running for the whole episode, so a knocked box still on its lane rides on with it, and
  once it slides off it meets the static surface again.
- a box on a curved path (the circular box) rests on the static belt under its own weight and
  is pushed along its path by a horizontal force on x and y only (a planar PD drive with
  feed-forward of the path's acceleration and of the sliding friction), limited to
  :data:`DRIVE_FORCE` in total magnitude, with the belt's friction acting on it; its height and
  orientation are the physics'. A push stronger than the drive moves it off its path.
- a box at rest is a free body on the belt.

Friction. PyBullet multiplies the two bodies' coefficients. The stated box-on-belt friction
:data:`BOX_FRICTION` = 0.8 is set on the boxes, and :data:`SURFACE_FRICTION` = 1.0 on the belt,
its lanes and the table, so the effective value box-on-belt is 0.8 x 1.0 = 0.8 (box on box:
0.64).

PyBullet's user constraints close a fraction ERP = 0.2 of their position error per step; each
lane's set point is placed at ``next + (1/ERP - 1) (next - now)`` so that the corrected step
lands on the trajectory's next position while the force limit allows (tracking error ~0.02 mm,
measured without contact).

A driven box more than :data:`KNOCK_DISTANCE` from its trajectory (or a riding box that far
from its lane's centre) is **knocked**: its drive lets go (a lane keeps running), and the
reason (what touched it, when, how far off) is kept in :attr:`Boxes.knocked`. The held box
leaves its drive the same way.
"""

from __future__ import annotations

import math

import numpy as np
import pybullet as pb

from ladybot.errors import LadybotError
from ladybot.sim.world import BOX_MASS, BOX_SIZE, DT, GRAVITY

BOX_FRICTION = 0.8
"""Lateral friction coefficient of the boxes: the stated box-on-belt friction (see the module docstring)."""
SURFACE_FRICTION = 1.0
"""Lateral friction coefficient of the belt, its lanes and the table: 1, so that PyBullet's product
with :data:`BOX_FRICTION` is the stated value."""
BOX_COLOURS = ((0.85, 0.2, 0.2, 1.0), (0.2, 0.45, 0.85, 1.0), (0.2, 0.7, 0.3, 1.0))
PLATE_THICKNESS = 0.005
"""Belt carriage plate thickness [m]; its top is the belt plane z = 0."""
PLATE_MASS = 0.5
"""Belt carriage plate mass [kg]."""
BELT_FORCE = 100.0
"""Force limit of the belt carriage's drive [N]."""
DRIVE_FORCE = 5.0
"""Limit of the curved-path box's horizontal drive force, in total magnitude [N]: about twice what
its path needs (sliding friction 0.8 x 0.187 kg x 9.81 = 1.5 N plus up to 1.1 N centripetal at
11 rad/s, 5 cm)."""
DRIVE_GAIN = 60.0
"""Bandwidth of the curved-path drive's PD [rad/s] (stiffness m w^2, damping 2 m w)."""
KNOCK_DISTANCE = 0.01
"""A driven box this far from its path [m] is knocked off it."""
ERP = 0.2
"""Error reduction of PyBullet's user constraints (its default), compensated in the set point."""
STRAIGHT_TOL = 1e-6
"""Largest distance of a path's points from its chord [m] for it to ride the belt."""
MOVING_TOL = 1e-9
"""Path length [m] under which a box is at rest."""

REST, BELT, DRIVE = "rest", "belt", "drive"
_PLATE_DROP = BOX_SIZE[2] / 2 + PLATE_THICKNESS / 2
"""Box centre to belt-plate centre, vertically [m]."""


def check_trajectories(positions: np.ndarray, n_boxes: int | None = None) -> np.ndarray:
    """``positions`` as float (N, T, 3), T >= 2, finite; with ``n_boxes``, N must equal it."""
    positions = np.asarray(positions, dtype=float)
    if n_boxes is not None and (
        positions.ndim != 3 or positions.shape[0] != n_boxes or positions.shape[2] != 3
    ):
        raise LadybotError(
            f"scene has {n_boxes} boxes; trajectories must be ({n_boxes}, T, 3), got {positions.shape}"
        )
    if positions.ndim != 3 or positions.shape[2] != 3 or positions.shape[1] < 2:
        raise LadybotError(f"positions must be (N, T, 3) with T >= 2, got {positions.shape}")
    if positions.shape[0] < 1 or not np.all(np.isfinite(positions)):
        raise LadybotError("positions must hold at least one box and only finite numbers")
    return positions


def motion_kind(path: np.ndarray) -> str:
    """How a (T, 3) path is driven: ``rest`` (it never moves), ``belt`` (a straight line) or
    ``drive`` (anything else)."""
    path = np.asarray(path, dtype=float)
    span = path[-1] - path[0]
    length = float(np.linalg.norm(span))
    if float(np.max(np.linalg.norm(path - path[0], axis=1))) < MOVING_TOL:
        return REST
    if length < MOVING_TOL:
        return DRIVE
    u = span / length
    rel = path - path[0]
    off = rel - np.outer(rel @ u, u)
    return BELT if float(np.max(np.linalg.norm(off, axis=1))) < STRAIGHT_TOL else DRIVE


def drive_set_point(target: np.ndarray, now: np.ndarray, erp: float = ERP) -> np.ndarray:
    """Constraint set point (3,) that moves a body at ``now`` (3,) onto ``target`` (3,) [m] in
    one step of a constraint closing ``erp`` of its error."""
    target = np.asarray(target, dtype=float)
    return target + (1.0 / erp - 1.0) * (target - np.asarray(now, dtype=float))


def curved_drive_force(ex: float, ey: float, vx: float, vy: float, ref_velocity: list[float],
                       ref_accel: list[float]) -> tuple[float, float]:
    """The curved-path drive's horizontal force (fx, fy) [N] on a box with path error (ex, ey)
    [m] and velocity (vx, vy) [m/s], where the path's velocity and acceleration are
    ``ref_velocity`` and ``ref_accel`` (x, y): PD (stiffness m w^2, damping 2 m w at
    :data:`DRIVE_GAIN`) plus the feed-forward of the acceleration and of the sliding friction
    along the path, limited to :data:`DRIVE_FORCE` in total magnitude."""
    rvx, rvy = ref_velocity
    ax, ay = ref_accel
    w = DRIVE_GAIN
    speed = math.hypot(rvx, rvy)
    slide = BOX_FRICTION * SURFACE_FRICTION * BOX_MASS * -GRAVITY / speed if speed > 1e-6 else 0.0
    fx = BOX_MASS * (ax - w * w * ex + 2 * w * (rvx - vx)) + slide * rvx
    fy = BOX_MASS * (ay - w * w * ey + 2 * w * (rvy - vy)) + slide * rvy
    norm = math.hypot(fx, fy)
    if norm > DRIVE_FORCE:
        fx, fy = fx * DRIVE_FORCE / norm, fy * DRIVE_FORCE / norm
    return fx, fy


def contact_names(client: int, body: int, bodies: list[int], robot: int | None) -> list[str]:
    """What touches ``body`` now: "the arm" (``robot``) and "box i" (``bodies[i]``), once each."""
    names = []
    for p in pb.getContactPoints(bodyA=body, physicsClientId=client):
        other = p[2]
        if other == robot:
            name = "the arm"
        elif other in bodies:
            name = f"box {bodies.index(other)}"
        else:
            continue
        if name not in names:
            names.append(name)
    return names


class Boxes:
    """The scene's boxes in ``client``, one body per trajectory of ``positions`` (N, T, 3) [m].

    static: body ids the belt plates (and riding boxes) pass through (the static belt, table,
    pedestal); robot: the arm's body id (to name what knocked a box).
    """

    def __init__(self, client: int, positions: np.ndarray, static: tuple[int, ...] = (),
                 robot: int | None = None) -> None:
        self.client = client
        self.static = tuple(static)
        self.robot = robot
        positions = check_trajectories(positions)
        self.n = positions.shape[0]
        half = tuple(s / 2 for s in BOX_SIZE)
        col = pb.createCollisionShape(pb.GEOM_BOX, halfExtents=half, physicsClientId=client)
        self.bodies: list[int] = []
        for i in range(self.n):
            vis = pb.createVisualShape(
                pb.GEOM_BOX, halfExtents=half, rgbaColor=BOX_COLOURS[i % 3], physicsClientId=client
            )
            body = pb.createMultiBody(BOX_MASS, col, vis, positions[i, 0], physicsClientId=client)
            pb.changeDynamics(body, -1, lateralFriction=BOX_FRICTION, physicsClientId=client)
            self.bodies.append(body)
        plate_half = (half[0], half[1], PLATE_THICKNESS / 2)
        pcol = pb.createCollisionShape(pb.GEOM_BOX, halfExtents=plate_half, physicsClientId=client)
        pvis = pb.createVisualShape(pb.GEOM_BOX, halfExtents=plate_half, rgbaColor=(0.3, 0.3, 0.3, 1),
                                    physicsClientId=client)
        self.plates: list[int] = []
        for i in range(self.n):
            plate = pb.createMultiBody(PLATE_MASS, pcol, pvis, (i, 5.0, -2.0), physicsClientId=client)
            pb.changeDynamics(plate, -1, lateralFriction=SURFACE_FRICTION, physicsClientId=client)
            for s in self.static:
                pb.setCollisionFilterPair(plate, s, -1, -1, 0, physicsClientId=client)
            self.plates.append(plate)
        for s in self.static:
            pb.changeDynamics(s, -1, lateralFriction=SURFACE_FRICTION, physicsClientId=client)
        self._drives: dict[int, int | None] = {}  # box index -> its lane's constraint (None: the PD drive)
        self._lanes: dict[int, int] = {}  # box index -> its lane's constraint, for the whole episode
        self.knocked: dict[int, str] = {}
        self.reset(positions)

    # ----------------------------------------------------------------- episode
    def reset(self, positions: np.ndarray) -> None:
        """New trajectories (N, T, 3) [m] (checked by the caller): every box (and plate) placed
        at frame 0 with the trajectory's velocity, its drive attached."""
        c = self.client
        for cid in self._lanes.values():
            pb.removeConstraint(cid, physicsClientId=c)
        self._drives, self._lanes = {}, {}
        self._on_lane: set[int] = set()  # knocked boxes still over their running lane
        self.drive_force = (0.0, 0.0)  # the last horizontal force of the curved-path drive [N]
        self._seen: np.ndarray | None = None
        self.knocked = {}
        self.positions = positions
        self.velocities = np.gradient(positions, DT, axis=1)
        self.kinds = [motion_kind(p) for p in positions]
        for body in (*self.bodies, *self.plates):
            # re-entering the broadphase drops the body's contact caches (their warm-start
            # impulses), which would otherwise carry the last episode into this one; the
            # filter itself stays PyBullet's default for a dynamic body (group 1, every mask bit)
            pb.setCollisionFilterGroupMask(body, -1, 1, -1, physicsClientId=c)
        for i, body in enumerate(self.bodies):
            p0, v0 = self.positions[i, 0], self.velocities[i, 0]
            pb.resetBasePositionAndOrientation(body, p0.tolist(), (0, 0, 0, 1), physicsClientId=c)
            pb.resetBaseVelocity(body, v0.tolist(), (0, 0, 0), physicsClientId=c)
            plate = self.plates[i]
            riding = self.kinds[i] == BELT
            for s in self.static:
                pb.setCollisionFilterPair(body, s, -1, -1, 0 if riding else 1, physicsClientId=c)
            if riding:
                q0 = self._plate_at(p0)
                pb.resetBasePositionAndOrientation(plate, q0.tolist(), (0, 0, 0, 1), physicsClientId=c)
                pb.resetBaseVelocity(plate, v0.tolist(), (0, 0, 0), physicsClientId=c)
                self._lanes[i] = self._drives[i] = pb.createConstraint(
                    plate, -1, -1, -1, pb.JOINT_FIXED, (0, 0, 0), (0, 0, 0), q0.tolist(), physicsClientId=c
                )
                pb.changeConstraint(self._lanes[i], maxForce=BELT_FORCE, physicsClientId=c)
            else:
                parked = (float(i), 5.0, -2.0)
                pb.resetBasePositionAndOrientation(plate, parked, (0, 0, 0, 1), physicsClientId=c)
                pb.resetBaseVelocity(plate, (0, 0, 0), (0, 0, 0), physicsClientId=c)
                if self.kinds[i] == DRIVE:
                    self._drives[i] = None
        self._paths = {i: self.positions[i].tolist() for i in self._drives}  # per-step reads as floats
        self._accels = {i: np.gradient(self.velocities[i], DT, axis=0)[:, :2].tolist()
                        for i in self._drives if self.kinds[i] == DRIVE}
        self._speeds = {i: self.velocities[i, :, :2].tolist() for i in self._accels}
        self._seen = None

    @staticmethod
    def _plate_at(box_centre: np.ndarray) -> np.ndarray:
        return np.asarray(box_centre, dtype=float) - [0.0, 0.0, _PLATE_DROP]

    def _target(self, i: int, frame: int) -> np.ndarray:
        return self.positions[i, min(frame, self.positions.shape[1] - 1)]

    def drive(self, frame: int, held: int | None) -> None:
        """Set every drive for the step from ``frame`` to ``frame + 1``; a box that is held or
        has left its path by more than :data:`KNOCK_DISTANCE` leaves its drive first."""
        c = self.client
        now = self._seen if self._seen is not None else self.centres()
        if held is not None and held in self._drives:
            self._let_go(held)
        if held is not None and held in self._on_lane:
            self._meet_static(held)
        if self._on_lane:
            self._left_lanes(now)
        gain = 1.0 / ERP - 1.0  # drive_set_point on plain floats (this runs every step)
        last = self.positions.shape[1] - 1
        plates = {i: pb.getBasePositionAndOrientation(self.plates[i], physicsClientId=c)[0] for i in self._lanes}
        rows = now.tolist()
        for i in list(self._drives):
            path = self._paths[i]  # the trajectory as floats (see reset)
            tx, ty, tz = path[min(frame, last)]
            nx, ny, nz = centre = rows[i]
            off_path = math.sqrt((nx - tx) ** 2 + (ny - ty) ** 2 + (nz - tz) ** 2)
            if self.kinds[i] == BELT:
                px, py, _ = plates[i]
                if math.hypot(nx - px, ny - py) > KNOCK_DISTANCE or off_path > KNOCK_DISTANCE:
                    self._knock(i, frame, now[i], self._target(i, frame))
            elif off_path > KNOCK_DISTANCE:
                self._knock(i, frame, now[i], self._target(i, frame))
            else:
                self._push(i, frame, last, nx - tx, ny - ty, centre)
        for i, cid in self._lanes.items():  # the belt keeps running, whatever rides it
            px, py, pz = plates[i]
            gx, gy, gz = self._paths_all(i)[min(frame + 1, last)]
            gz -= _PLATE_DROP  # _plate_at on floats: the same bits
            point = [gx + gain * (gx - px), gy + gain * (gy - py), gz + gain * (gz - pz)]
            pb.changeConstraint(cid, point, maxForce=BELT_FORCE, physicsClientId=c)

    def _paths_all(self, i: int) -> list:
        path = self._paths.get(i)
        if path is None:  # a lane whose box left its drive: its path, read once
            path = self._paths[i] = self.positions[i].tolist()
        return path

    def _push(self, i: int, frame: int, last: int, ex: float, ey: float, centre: list[float] | None = None) -> None:
        """The curved-path drive's force (:func:`curved_drive_force`) for this step on path error
        (ex, ey) [m], at the box's centre ``centre`` (3,) [m] (None: read from the physics)."""
        c = self.client
        body = self.bodies[i]
        if centre is None:
            centre = pb.getBasePositionAndOrientation(body, physicsClientId=c)[0]
        (vx, vy, _), _ = pb.getBaseVelocity(body, physicsClientId=c)
        k = min(frame, last)
        fx, fy = curved_drive_force(ex, ey, vx, vy, self._speeds[i][k], self._accels[i][k])
        pb.applyExternalForce(body, -1, (fx, fy, 0.0), centre, pb.WORLD_FRAME, physicsClientId=c)
        self.drive_force = (fx, fy)

    def _let_go(self, i: int, on_lane: bool = False) -> None:
        """Box ``i`` leaves its drive; a riding box knocked (``on_lane``) stays on its running lane
        until it slides off it, a held one meets the belt and table again at once."""
        self._drives.pop(i)
        if self.kinds[i] == BELT:
            if on_lane:
                self._on_lane.add(i)
            else:
                self._meet_static(i)

    def _meet_static(self, i: int) -> None:
        self._on_lane.discard(i)
        for s in self.static:
            pb.setCollisionFilterPair(self.bodies[i], s, -1, -1, 1, physicsClientId=self.client)

    def _left_lanes(self, now: np.ndarray) -> None:
        """Knocked boxes that slid off their lane's footprint meet the static belt and table."""
        for i in list(self._on_lane):
            px, py, _ = pb.getBasePositionAndOrientation(self.plates[i], physicsClientId=self.client)[0]
            nx, ny, _ = now[i].tolist()
            if abs(nx - px) > BOX_SIZE[0] / 2 or abs(ny - py) > BOX_SIZE[1] / 2:
                self._meet_static(i)

    def _knock(self, i: int, frame: int, now: np.ndarray, target: np.ndarray) -> None:
        by = self._contacts(i)
        off = float(np.linalg.norm(now - target))
        self.knocked[i] = (f"box {i} knocked off its path at frame {frame} ({off * 1000:.0f} mm off)"
                           + (f" by {', '.join(by)}" if by else " (no contact in the last step)"))
        self._let_go(i, on_lane=True)

    def _contacts(self, i: int) -> list[str]:
        return contact_names(self.client, self.bodies[i], self.bodies, self.robot)

    def centres(self) -> np.ndarray:
        """Simulated box centres (N, 3) [m] (a fresh array; the read is kept for :meth:`drive`
        until the physics steps, :meth:`stepped`, or the boxes are reset)."""
        c = self.client
        self._seen = np.array([pb.getBasePositionAndOrientation(b, physicsClientId=c)[0] for b in self.bodies])
        return self._seen.copy()

    def stepped(self) -> None:
        """The physics stepped: the centres last read are stale."""
        self._seen = None
