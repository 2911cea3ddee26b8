"""The boxes' drives leave the box to physics (ladybot.sim.boxes): a circular box rests on the belt
under its own weight and is pushed by a limited horizontal force against the belt's friction; the
belt keeps running, and a knocked box on it rides on; the friction in effect is the stated one."""

from __future__ import annotations

import math

import numpy as np
import pybullet as pb
import pytest

from ladybot.sim import boxes as b
from ladybot.sim.scene import Command, Scene
from ladybot.sim.world import BOX_MASS, BOX_SIZE, DT, GRAVITY

Z = BOX_SIZE[2] / 2
T = 400


def _circle(cx: float, cy: float, radius: float = 0.05, omega: float = 6.0) -> np.ndarray:
    t = np.arange(T) * DT
    return np.stack([cx + radius * np.cos(omega * t), cy + radius * np.sin(omega * t), np.full(T, Z)], axis=1)


def _line(x: float, y0: float, v: float = 0.2) -> np.ndarray:
    t = np.arange(T) * DT
    return np.stack([np.full(T, x), y0 + v * t, np.full(T, Z)], axis=1)


@pytest.fixture(scope="module")
def scene():
    pos = np.stack([_line(0.45, -0.3), _circle(0.6, 0.2), np.tile([0.6, -0.25, Z], (T, 1))])
    s = Scene(pos)
    yield s
    s.close()


def _normal_force(scene: Scene, body: int) -> float:
    """Total normal force on ``body`` from the static belt and table and the belt's lanes [N]."""
    c = scene.client
    others = {scene.static.belt, scene.static.table, *scene.boxes.plates}
    return sum(p[9] for p in pb.getContactPoints(bodyA=body, physicsClientId=c) if p[2] in others)


def test_the_circular_box_rests_on_the_belt_under_its_weight(scene: Scene):
    """Its normal force on the belt is its weight (within 5 %), it follows its circle by a force
    no larger than DRIVE_FORCE in total, and the belt's friction acts on it (the drive's force
    exceeds what the circle's acceleration alone needs)."""
    scene.reset()
    body, weight = scene.boxes.bodies[1], BOX_MASS * -GRAVITY
    assert scene.boxes.kinds[1] == b.DRIVE
    normal, forces, errors = [], [], []
    for _ in range(240):
        obs, terminated, _, info = scene.step(Command())
        assert not terminated, info["fault"]
        normal.append(_normal_force(scene, body))
        forces.append(math.hypot(*scene.boxes.drive_force))
        errors.append(float(np.linalg.norm(obs.boxes[1] - scene.boxes.positions[1, obs.frame])))
    assert np.mean(normal[40:]) == pytest.approx(weight, rel=0.05)
    assert max(forces) <= b.DRIVE_FORCE + 1e-9
    centripetal = BOX_MASS * 6.0**2 * 0.05  # 0.34 N
    friction = b.BOX_FRICTION * b.SURFACE_FRICTION * weight  # 1.47 N
    assert np.median(forces[40:]) == pytest.approx(math.hypot(centripetal, friction), rel=0.15)
    assert max(errors[40:]) < 0.003 and scene.boxes.knocked == {}


def test_the_drive_is_limited_in_total_magnitude(scene: Scene):
    """Held 3 cm off its path (a large error on both axes) the drive pushes with DRIVE_FORCE in
    total, not per axis."""
    scene.reset()
    scene.step(Command())
    scene.boxes._push(1, 1, T - 1, 0.03, 0.03)
    assert math.hypot(*scene.boxes.drive_force) == pytest.approx(b.DRIVE_FORCE)


def test_a_knocked_box_rides_on_with_the_belt(scene: Scene):
    """A sideways shove knocks the linear box 1.5 cm off its path, still over its lane: the drive
    lets go, and the running belt carries it on at the belt's speed."""
    scene.reset()
    body, c = scene.boxes.bodies[0], scene.client
    for _ in range(60):
        scene.step(Command())
    for _ in range(6):  # 6 steps of 4 N along x: the box slides sideways on its lane
        pos, _ = pb.getBasePositionAndOrientation(body, physicsClientId=c)
        pb.applyExternalForce(body, -1, (4.0, 0, 0), pos, pb.WORLD_FRAME, physicsClientId=c)
        obs, *_ = scene.step(Command())
    for _ in range(30):
        obs, *_ = scene.step(Command())
        if 0 in obs.knocked:
            break
    assert 0 in obs.knocked and "no contact" in scene.boxes.knocked[0]
    y0, f0 = obs.boxes[0, 1], obs.frame
    for _ in range(120):
        obs, *_ = scene.step(Command())
    speed = (obs.boxes[0, 1] - y0) / ((obs.frame - f0) * DT)
    assert speed == pytest.approx(0.2, rel=0.05)  # the belt's 0.2 m/s
    assert abs(obs.boxes[0, 0] - 0.45) > b.KNOCK_DISTANCE  # still off its path, riding beside it


def test_the_effective_friction_is_the_stated_one(scene: Scene):
    """PyBullet multiplies the coefficients: box 0.8 x belt 1.0 = the stated 0.8."""
    c = scene.client
    box = pb.getDynamicsInfo(scene.boxes.bodies[2], -1, physicsClientId=c)[1]
    belt = pb.getDynamicsInfo(scene.static.belt, -1, physicsClientId=c)[1]
    lane = pb.getDynamicsInfo(scene.boxes.plates[0], -1, physicsClientId=c)[1]
    assert box * belt == pytest.approx(0.8) and box * lane == pytest.approx(0.8)
