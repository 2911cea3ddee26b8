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
