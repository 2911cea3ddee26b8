"""The PyBullet scene: loading, stepping, IK, suction, faults, rendering."""

from __future__ import annotations

import math

import numpy as np
import pytest

from ladybot.errors import LadybotError
from ladybot.sim.scene import HOME, Scene, SceneFault

Z = 0.0175


def _resting(points: list[tuple[float, float]], t: int = 400) -> np.ndarray:
    """(N, T, 3) boxes at rest at the given (x, y)."""
    return np.stack([np.tile([x, y, Z], (t, 1)) for x, y in points])


@pytest.fixture(scope="module")
def scene():
    s = Scene(_resting([(0.4, 0.0), (0.6, 0.25), (0.6, -0.25)]))
    yield s
    s.close()


def test_scene_loads_at_home_and_steps(scene: Scene) -> None:
    scene.reset()
    assert len(scene.arm.joints) == 6
    assert np.all(scene.arm.lower >= -2 * math.pi) and np.all(scene.arm.upper <= 2 * math.pi)
    np.testing.assert_allclose(scene.cup_position(), HOME, atol=2e-3)
    for _ in range(60):
        scene.step()
    assert scene.frame == 60
    np.testing.assert_allclose(scene.cup_position(), HOME, atol=3e-3)
    _, dq = scene.joint_state()
    assert np.all(np.abs(dq) < 0.05)


def test_boxes_follow_trajectories_exactly() -> None:
    t = 100
    pos = _resting([(0.4, 0.0), (0.6, 0.25), (0.6, -0.25)], t)
    pos[0, :, 1] = np.linspace(-0.2, 0.2, t)
    with Scene(pos) as s:
        for _ in range(40):
            s.step()
        # state after step k holds frame k-1 driven plus one physics step; drive and compare
        s._drive_boxes(s.frame)
        np.testing.assert_allclose(s.box_positions(), pos[:, s.frame], atol=1e-9)


def test_ik_reaches_workspace_corners_and_rejects_far_points(scene: Scene) -> None:
    for x in (0.3, 0.7):
        for y in (-0.4, 0.4):
            scene._set_twin(scene.home_q)
            q = scene.solve_ik(np.array([x, y, 0.035]))
            assert np.all(q >= scene.arm.lower) and np.all(q <= scene.arm.upper)
    scene._set_twin(scene.home_q)
    with pytest.raises(SceneFault, match="ik: cannot reach"):
        scene.solve_ik(np.array([1.5, 0.0, 0.1]))


def _drive_to(scene: Scene, target: np.ndarray, steps: int) -> None:
    for _ in range(steps):
        scene.command_position(target)
        scene.step()


def test_suction_attaches_only_the_touching_box_and_releases(scene: Scene) -> None:
    scene.reset()
    assert scene.suction_on() is None, "nothing touches the cup at home"
    top = 2 * Z
    _drive_to(scene, np.array([0.6, 0.25, top + 0.02]), 150)
    assert scene.touching_boxes() == []
    assert scene.suction_on() is None
    for _ in range(80):
        if scene.touching_boxes():
            break
        _drive_to(scene, np.array([0.6, 0.25, top - 0.004]), 1)
    assert scene.touching_boxes() == [1]
    assert scene.suction_on() == 1
    assert scene.suction and scene.held == 1
    _drive_to(scene, np.array([0.6, 0.25, top + 0.15]), 150)
    boxes = scene.box_positions()
    assert boxes[1, 2] > Z + 0.1, "held box lifted by the suction"
    np.testing.assert_allclose(boxes[[0, 2]], [[0.4, 0.0, Z], [0.6, -0.25, Z]], atol=1e-4)
    scene.release()
    assert not scene.suction and scene.held is None
    for _ in range(120):
        scene.step()
    assert scene.box_positions()[1, 2] < Z + 0.01, "released box fell back onto the belt"


def test_box_leaving_workspace_is_a_fault() -> None:
    pos = _resting([(0.4, 0.0), (0.6, 0.25), (0.6, -0.25)], 50)
    pos[2, 10:, 0] = 1.2
    with Scene(pos) as s:
        with pytest.raises(SceneFault, match="box 2 left the workspace"):
            for _ in range(20):
                s.step()


def test_bad_trajectories_are_rejected(scene: Scene) -> None:
    with pytest.raises(LadybotError):
        Scene(np.zeros((3, 10)))
    bad = _resting([(0.4, 0.0), (0.6, 0.25), (0.6, -0.25)])
    bad[0, 5, 0] = np.nan
    with pytest.raises(LadybotError):
        Scene(bad)
    with pytest.raises(LadybotError):
        scene.reset(_resting([(0.4, 0.0), (0.6, 0.25)]))


def test_render_returns_rgb_image(scene: Scene) -> None:
    scene.reset()
    scene.set_markers(np.array([[0.5, 0.0, 0.1]]))
    img = scene.render(64, 48)
    assert img.shape == (48, 64, 3) and img.dtype == np.uint8
    assert img.std() > 5
    scene.set_markers(np.zeros((0, 3)))
