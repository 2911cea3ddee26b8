"""The suction cup against its stated figures (ladybot.sim.gripper): where a seal forms, what it
holds, where it lets go, and how it complies. Every limit is checked just below (holds) and just
above (breaks, with the reason recorded)."""

from __future__ import annotations

import math

import numpy as np
import pybullet as pb
import pytest

from ladybot.sim import gripper as g
from ladybot.sim.scene import Command, Scene
from ladybot.sim.world import BOX_MASS, BOX_SIZE

Z = BOX_SIZE[2] / 2
TOP = 2 * Z
BOX = np.array([0.6, 0.25])
"""Where box 1 rests (x, y) [m]; the other two lie out of the way."""
WEIGHT = BOX_MASS * 9.81
DOWN = np.diag([1.0, -1.0, -1.0])
"""A cup pointing down (its axis along -z)."""


@pytest.fixture(scope="module")
def scene():
    pos = np.stack([np.tile([x, y, Z], (400, 1)) for x, y in [(0.4, 0.0), (*BOX, ), (0.6, -0.25)]])
    s = Scene(pos)
    yield s
    s.close()


def _drive(scene: Scene, target, steps: int, suction: bool = False, load=None):
    obs = info = None
    for k in range(steps):
        if load is not None:
            load(k)
        obs, terminated, _, info = scene.step(Command(np.asarray(target, float), suction))
        assert not terminated, info["fault"]
    return obs, info


def _touch(scene: Scene, xy, suction: bool = True):
    """Lower the cup over ``xy`` until it touches box 1 (suction as given); the last observation."""
    scene.reset()
    obs, _ = _drive(scene, [*xy, TOP + 0.02], 150)
    for _ in range(80):
        if 1 in obs.touching:
            break
        obs, _ = _drive(scene, [*xy, TOP - 0.004], 1, suction=suction)
    assert 1 in obs.touching
    return obs


# ------------------------------------------------------------------ where a seal forms
def test_coverage_of_the_disc_by_geometry():
    """The seal quality: the share of the cup's disc over the face, within the lip's bridge."""
    half, box = np.asarray(BOX_SIZE) / 2, np.zeros(3)

    def q(dx: float, gap: float) -> float:
        return g.coverage(np.array([half[0] + dx, 0.0, half[2] + gap]), DOWN, box, np.eye(3))[0]

    assert q(-0.03, 0.0) == 1.0 and q(-0.03, 0.0009) == 1.0  # well inside, gaps the lip bridges
    assert q(-0.03, 0.0015) == 0.0  # a 1.5 mm air gap: nothing seals
    assert q(-0.012, 0.0005) > g.MIN_COVERAGE  # centre 12 mm inside the edge
    assert q(-g.EDGE_MARGIN - 0.001, 0.0005) >= g.MIN_COVERAGE > q(-g.EDGE_MARGIN + 0.002, 0.0005)
    assert q(0.0195, 0.0005) < 0.05  # centre 19.5 mm past the edge: a sliver
    # the stated margin is the geometry's: a circular segment of 30 % lies beyond a chord at 0.32 r
    x = g.EDGE_MARGIN / g.CUP_RADIUS
    assert (math.acos(x) - x * math.sqrt(1 - x * x)) / math.pi == pytest.approx(1 - g.MIN_COVERAGE, abs=0.005)
    tilted = DOWN @ np.array(pb.getMatrixFromQuaternion(pb.getQuaternionFromEuler((0.2, 0, 0)))).reshape(3, 3)
    assert g.coverage(np.array([0.0, 0.0, half[2]]), tilted, box, np.eye(3))[0] < g.MIN_COVERAGE  # 11 deg: the lip gapes


def test_an_edge_contact_does_not_seal_and_a_face_contact_does(scene: Scene):
    edge = BOX[0] + BOX_SIZE[0] / 2  # the box's +x edge
    obs = _touch(scene, (edge + 0.0195, BOX[1]))  # cup centre 19.5 mm past the edge, its rim on the box
    for _ in range(30):
        obs, _ = _drive(scene, [edge + 0.0195, BOX[1], TOP - 0.004], 1, suction=True)
        assert obs.held is None
    obs = _touch(scene, (edge - 0.003, BOX[1]))  # centre 3 mm inside the edge: 62 % of the disc
    for _ in range(30):
        obs, _ = _drive(scene, [edge - 0.003, BOX[1], TOP - 0.004], 1, suction=True)
        assert obs.held is None
    obs = _touch(scene, (edge - 0.012, BOX[1]))  # 12 mm inside: seals
    obs, _ = _drive(scene, [edge - 0.012, BOX[1], TOP - 0.004], 2, suction=True)
    assert obs.held == 1 and g.MIN_COVERAGE <= scene.gripper.seal.quality < 1.0


def test_a_gap_the_lip_cannot_bridge_does_not_seal(scene: Scene):
    scene.reset()
    obs, _ = _drive(scene, [*BOX, TOP + 0.0015], 200)  # hover 1.5 mm over the face
    gap = obs.cup[2] - TOP
    assert gap == pytest.approx(0.0015, abs=2e-4) and 1 in obs.touching  # within the touch tolerance
    for _ in range(30):
        obs, _ = _drive(scene, [*BOX, TOP + 0.0015], 1, suction=True)
        assert obs.held is None
    obs, _ = _drive(scene, [*BOX, TOP + 0.0005], 100)  # 0.5 mm: the lip bridges it
    obs, _ = _drive(scene, [*BOX, TOP + 0.0005], 1, suction=True)
    assert obs.held == 1 and scene.gripper.seal.quality == 1.0


# ------------------------------------------------------------------ what it holds
def _lifted(scene: Scene):
    """Seal on box 1's centre and lift it 15 cm; settle."""
    _touch(scene, BOX, suction=False)
    obs, _ = _drive(scene, [*BOX, TOP - 0.004], 1, suction=True)
    assert obs.held == 1
    above = [*BOX, TOP + 0.15]
    obs, _ = _drive(scene, above, 200, suction=True)
    assert obs.held == 1 and obs.boxes[1, 2] > Z + 0.12
    return above


def test_the_cup_complies_along_its_axis(scene: Scene):
    """The held box hangs on a spring: it sags weight / stiffness below the sealed pose; the seal
    carries the weight as its axial pull."""
    _lifted(scene)
    seal = scene.gripper.seal
    assert seal.loads[0] == pytest.approx(WEIGHT, rel=0.02) and seal.loads[1] < 0.05 and seal.loads[2] < 0.01
    tip, rot = scene.gripper.cup_frame()
    pos, box_rot = (np.array(x) for x in pb.getBasePositionAndOrientation(seal.body, physicsClientId=scene.client))
    point = pos + np.array(pb.getMatrixFromQuaternion(box_rot)).reshape(3, 3) @ seal.point
    sag = float((rot.T @ (point - tip))[2])
    assert sag == pytest.approx(WEIGHT / g.AXIAL_STIFFNESS, rel=0.05)  # 0.46 mm


def _load(scene: Scene, kind: str, value: float, steps: int = 240):
    """Ramp ``kind`` (axial: a downward pull at the box's centre; shear: a horizontal force at the
    sealed point; peel: a torque about a horizontal axis) on the held box up to ``value`` over 120
    steps and keep it; returns why the seal broke (None if it held)."""
    above = _lifted(scene)
    body, c = scene.boxes.bodies[1], scene.client

    def push(k: int):
        f = value * min(1.0, (k + 1) / 120)
        pos, orn = pb.getBasePositionAndOrientation(body, physicsClientId=c)
        if kind == "axial":
            pb.applyExternalForce(body, -1, (0, 0, -f), pos, pb.WORLD_FRAME, physicsClientId=c)
        elif kind == "shear":
            point = np.array(pos) + np.array(pb.getMatrixFromQuaternion(orn)).reshape(3, 3) @ scene.gripper.seal.point
            pb.applyExternalForce(body, -1, (f, 0, 0), point.tolist(), pb.WORLD_FRAME, physicsClientId=c)
        else:
            pb.applyExternalTorque(body, -1, (f, 0, 0), pb.WORLD_FRAME, physicsClientId=c)

    broke = None
    for k in range(steps):
        if scene.gripper.seal is None:
            break
        push(k)
        obs, terminated, _, info = scene.step(Command(np.asarray(above, float), True))
        assert not terminated, info["fault"]
        broke = broke or info["seal_broke"]
    return broke


@pytest.mark.parametrize(("kind", "limit", "name"), [
    ("axial", g.AXIAL_LIMIT - WEIGHT, "axial pull"),  # the pull adds to the box's weight
    ("shear", g.SHEAR_LIMIT, "shear"),
    ("peel", g.PEEL_LIMIT, "peel moment"),
])
def test_each_limit_holds_just_below_and_breaks_just_above(scene: Scene, kind: str, limit: float, name: str):
    assert (g.AXIAL_LIMIT, g.SHEAR_LIMIT, g.PEEL_LIMIT) == pytest.approx((37.70, 18.85, 0.754), abs=0.01)
    assert _load(scene, kind, 0.95 * limit) is None
    assert scene.gripper.seal is not None and scene.held == 1
    broke = _load(scene, kind, 1.05 * limit)
    assert broke is not None and f": {name} " in broke and "box 1" in broke
    assert scene.gripper.seal is None and scene.gripper.broke == broke
    obs, _ = _drive(scene, [*BOX, TOP + 0.15], 120)  # suction off (on, the face still under the lip would seal again)
    assert obs.held is None and obs.boxes[1, 2] < Z + 0.01, "the dropped box fell back onto the belt"


def test_a_push_along_the_axis_never_breaks_the_seal(scene: Scene):
    """Pressing the box onto the cup (an upward push twice the axial limit) compresses the
    bellows; only a pull lets go."""
    body, c = scene.boxes.bodies[1], scene.client
    above = _lifted(scene)
    for k in range(120):
        pos, _ = pb.getBasePositionAndOrientation(body, physicsClientId=c)
        f = 2 * g.AXIAL_LIMIT * min(1.0, (k + 1) / 60)
        pb.applyExternalForce(body, -1, (0, 0, f), pos, pb.WORLD_FRAME, physicsClientId=c)
        obs, _, _, info = scene.step(Command(np.asarray(above, float), True))
        assert info["seal_broke"] is None and obs.held == 1


def _reference_wrench(gripper: g.SuctionGripper) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(point, force, torque) of the held box's spring-damper by the world-frame equations with
    numpy (the implicit step of :meth:`SuctionGripper.apply` as first written: the inverse mass
    at the sealed point, the springs rotated into the world, two 3x3 solves)."""
    seal, c, dt = gripper.seal, gripper.client, g.DT
    st = pb.getLinkState(gripper.robot, gripper.cup_link, computeLinkVelocity=1, computeForwardKinematics=True,
                         physicsClientId=c)
    tip, rot = np.array(st[4]), np.array(pb.getMatrixFromQuaternion(st[5])).reshape(3, 3)
    w_cup = np.array(st[7])
    v_tip = np.array(st[6]) + np.cross(w_cup, tip - np.array(st[0]))
    pos, orn = pb.getBasePositionAndOrientation(seal.body, physicsClientId=c)
    box_rot = np.array(pb.getMatrixFromQuaternion(orn)).reshape(3, 3)
    v, w = (np.array(x) for x in pb.getBaseVelocity(seal.body, physicsClientId=c))
    r = box_rot @ seal.point
    point = np.array(pos) + r
    inertia = BOX_MASS * (np.sum(np.square(BOX_SIZE)) - np.square(BOX_SIZE)) / 12.0
    inv_inertia = box_rot @ np.diag(1.0 / inertia) @ box_rot.T
    skew = np.array([[0.0, -r[2], r[1]], [r[2], 0.0, -r[0]], [-r[1], r[0], 0.0]])
    inv_mass = np.eye(3) / BOX_MASS - skew @ inv_inertia @ skew
    k = np.array([g.LATERAL_STIFFNESS, g.LATERAL_STIFFNESS, g.AXIAL_STIFFNESS])
    d = 2 * g.DAMPING_RATIO * np.sqrt(k * BOX_MASS)
    stiff, damp = rot @ np.diag(k) @ rot.T, rot @ np.diag(d + dt * k) @ rot.T
    rate = v + np.cross(w, r) - v_tip + dt * np.array([0.0, 0.0, g.GRAVITY])
    force = -np.linalg.solve(np.eye(3) + dt * damp @ inv_mass, stiff @ (point - tip) + damp @ rate)
    d_rot = 2 * g.DAMPING_RATIO * math.sqrt(g.ROTATION_STIFFNESS * float(inertia.min())) + dt * g.ROTATION_STIFFNESS
    q = box_rot @ (rot @ seal.rel_rot).T
    angle = math.acos(min(1.0, max(-1.0, (float(np.trace(q)) - 1.0) / 2.0)))
    axis = np.array([q[2, 1] - q[1, 2], q[0, 2] - q[2, 0], q[1, 0] - q[0, 1]])
    tilt = 0.5 * axis if math.sin(angle) < 1e-9 else axis * (angle / (2.0 * math.sin(angle)))
    torque = -np.linalg.solve(np.eye(3) + dt * d_rot * inv_inertia, g.ROTATION_STIFFNESS * tilt + d_rot * (w - w_cup))
    return point, force, torque


def test_the_float_spring_is_the_world_frame_solve(scene: Scene, monkeypatch: pytest.MonkeyPatch):
    """apply() works in the cup frame on plain floats (for speed); on a box sealed 15 mm off its
    centre, swung sideways and twisted, its force, point and torque are those of the world-frame
    solve with numpy to 1e-9 relative, and its loads are that force's and torque's."""
    _touch(scene, BOX + [0.015, -0.01], suction=False)
    obs, _ = _drive(scene, [*(BOX + [0.015, -0.01]), TOP - 0.004], 1, suction=True)
    assert obs.held == 1
    body, c = scene.boxes.bodies[1], scene.client
    applied: dict[str, tuple] = {}
    real_force, real_torque = pb.applyExternalForce, pb.applyExternalTorque
    monkeypatch.setattr(g.pb, "applyExternalForce", lambda b, link, f, p, *a, **k: (
        applied.update(force=f, point=p), real_force(b, link, f, p, *a, **k)))
    monkeypatch.setattr(g.pb, "applyExternalTorque", lambda b, link, t, *a, **k: (
        applied.update(torque=t), real_torque(b, link, t, *a, **k)))
    checked = 0
    for k in range(160):
        target = [BOX[0] + 0.06 * math.sin(k / 20), BOX[1], TOP + 0.1 * min(1.0, k / 60)]
        if 40 <= k < 100:  # a twist and a tilt on the box, so the rotational springs work
            pb.applyExternalTorque(body, -1, (0.2, 0.0, 0.1), pb.WORLD_FRAME, physicsClientId=c)
        # nothing before apply() in the step changes the state, so this is what apply() sees
        point, force, torque = _reference_wrench(scene.gripper)
        _, rot = scene.gripper.cup_frame()
        applied.clear()
        obs, terminated, _, info = scene.step(Command(np.asarray(target, float), True))
        assert not terminated and obs.held == 1, info
        scale_f, scale_t = max(1.0, float(np.abs(force).max())), max(0.01, float(np.abs(torque).max()))
        assert np.allclose(applied["point"], point, rtol=0, atol=1e-12)
        assert np.allclose(applied["force"], force, rtol=0, atol=1e-9 * scale_f)
        assert np.allclose(applied["torque"], torque, rtol=0, atol=1e-9 * scale_t)
        fc, tc = rot.T @ force, rot.T @ torque
        assert scene.gripper.seal.loads == pytest.approx(
            (-fc[2], math.hypot(fc[0], fc[1]), math.hypot(tc[0], tc[1])), rel=1e-9, abs=1e-9 * scale_f)
        checked += float(np.abs(torque).max()) > 1e-3
    assert checked > 50  # steps with a real torque on the seal
