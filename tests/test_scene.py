"""The PyBullet scene: loading, stepping, IK, suction, faults, rendering."""

from __future__ import annotations

import math

import numpy as np
import pytest

from ladybot.errors import LadybotError
from ladybot.sim.scene import HOME, Command, Scene, SceneFault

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
    obs = scene.reset()
    assert len(scene.arm.joints) == 6
    assert np.all(scene.arm.lower >= -2 * math.pi) and np.all(scene.arm.upper <= 2 * math.pi)
    np.testing.assert_allclose(obs.cup, HOME, atol=2e-3)
    assert obs.frame == 0 and obs.held is None and obs.touching == ()
    for _ in range(60):
        obs, terminated, truncated, info = scene.step()
        assert not terminated and not truncated and info["fault"] is None
    assert scene.frame == 60 and obs.frame == 60
    np.testing.assert_allclose(obs.cup, HOME, atol=3e-3)
    assert np.all(np.abs(obs.dq) < 0.05)


def test_boxes_follow_trajectories_exactly() -> None:
    t = 100
    pos = _resting([(0.4, 0.0), (0.6, 0.25), (0.6, -0.25)], t)
    pos[0, :, 1] = np.linspace(-0.2, 0.2, t)
    with Scene(pos) as s:
        for _ in range(40):
            s.step()
        # state after step k holds frame k-1 driven plus one physics step; drive and compare
        s.boxes.drive(s.frame, s.held)
        np.testing.assert_allclose(s.boxes.centres(), pos[:, s.frame], atol=1e-9)


def test_ik_reaches_workspace_corners_and_rejects_far_points(scene: Scene) -> None:
    for x in (0.3, 0.7):
        for y in (-0.4, 0.4):
            scene.arm.set_twin(scene.home_q)
            q = scene.arm.solve_ik(np.array([x, y, 0.035]))
            assert np.all(q >= scene.arm.lower) and np.all(q <= scene.arm.upper)
    scene.arm.set_twin(scene.home_q)
    with pytest.raises(SceneFault, match="ik: cannot reach"):
        scene.arm.solve_ik(np.array([1.5, 0.0, 0.1]))
    obs, terminated, _, info = scene.step(Command(np.array([1.5, 0.0, 0.1])))
    assert terminated and info["fault"].startswith("ik: cannot reach")


def _drive_to(scene: Scene, target: np.ndarray, steps: int, suction: bool = False):
    obs = None
    for _ in range(steps):
        obs, terminated, _, info = scene.step(Command(target, suction))
        assert not terminated, info["fault"]
    return obs


def test_suction_attaches_only_the_touching_box_and_releases(scene: Scene) -> None:
    obs = scene.reset()
    obs, *_ = scene.step(Command(None, suction=True))
    assert obs.held is None, "nothing touches the cup at home"
    top = 2 * Z
    obs = _drive_to(scene, np.array([0.6, 0.25, top + 0.02]), 150, suction=True)
    assert obs.touching == () and obs.held is None
    for _ in range(80):
        if obs.touching:
            break
        obs = _drive_to(scene, np.array([0.6, 0.25, top - 0.004]), 1)
    assert obs.touching == (1,)
    obs = _drive_to(scene, np.array([0.6, 0.25, top + 0.15]), 150, suction=True)
    assert scene.gripper.on and scene.held == 1 and obs.held == 1
    assert obs.boxes[1, 2] > Z + 0.1, "held box lifted by the suction"
    np.testing.assert_allclose(obs.boxes[[0, 2]], [[0.4, 0.0, Z], [0.6, -0.25, Z]], atol=1e-4)
    obs, *_ = scene.step(Command(None, suction=False))
    assert not scene.gripper.on and scene.held is None and obs.held is None
    for _ in range(120):
        obs, *_ = scene.step()
    assert obs.boxes[1, 2] < Z + 0.01, "released box fell back onto the belt"


def test_box_leaving_workspace_is_a_fault() -> None:
    pos = _resting([(0.4, 0.0), (0.6, 0.25), (0.6, -0.25)], 50)
    pos[2, 10:, 0] = 1.2
    with Scene(pos) as s:
        faults = [s.step()[3]["fault"] for _ in range(20)]
        first = next(i for i, f in enumerate(faults) if f is not None)
        assert first >= 8 and faults[first].startswith("box 2 left the workspace")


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
