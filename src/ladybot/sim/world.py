"""The physics world: PyBullet client, gravity, time step, the static cell, shared constants.

Frame: robot base at the origin, the conveyor belt's surface is the plane z = 0 (the table top
lies 5 mm under it, the belt being 5 mm thick), workspace x in [0.30, 0.70], y in
[-0.40, 0.40] m. The robot stands on a pedestal whose top is flush with the belt. Boxes
(0.089 x 0.110 x 0.035 m, the YCB pudding box) lie flat, centre at z = 0.0175.

This module is the one place for the simulation period and the box's size; the controller,
the episode loop and the experiments import them from here.
"""

from __future__ import annotations

import os
import sys
from dataclasses import dataclass

import pybullet as pb

from ladybot.errors import LadybotError

DT = 1.0 / 240.0
"""Control and simulation period [s] (240 Hz)."""
FPS = 1.0 / DT
"""Frames per second of trajectories and simulation [Hz]."""
BOX_SIZE = (0.089, 0.110, 0.035)
"""Pudding box full extents (x, y, z) [m]."""
BOX_HALF_HEIGHT = BOX_SIZE[2] / 2
"""Distance from a flat-lying box's centre to its top face [m]."""
BOX_MASS = 0.187
"""Pudding box mass [kg]."""
WORKSPACE_X = (0.30, 0.70)
WORKSPACE_Y = (-0.40, 0.40)
"""Workspace bounds of box centres [m]."""
GRAVITY = -9.81
"""Gravity along z [m/s^2]."""
SOLVER_ITERATIONS = 50
"""Constraint-solver iterations per step (PyBullet's default, set explicitly)."""
DETERMINISTIC_PAIRS = 1
"""Sort the broadphase's overlapping pairs every step (``deterministicOverlappingPairs``), so
that the solver meets the contacts in an order that does not depend on the broadphase tree's
history: a scene reused for many episodes then gives each the bits a fresh scene gives it
(with :meth:`ladybot.sim.boxes.Boxes.reset` clearing the boxes' contact caches)."""
PEDESTAL_HEIGHT = 0.75
"""Height of the robot's pedestal and of the table's legs [m]."""


def has_display() -> bool:
    """Whether a GUI window can open: a display on Linux/BSD (X11 or Wayland); always elsewhere."""
    if sys.platform.startswith(("linux", "freebsd", "openbsd")):
        return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))
    return True


def connect(gui: bool = False) -> int:
    """A fresh PyBullet client (GUI or headless DIRECT) with gravity and the fixed step DT.

    Raises LadybotError for ``gui`` without a display (PyBullet would abort the process)."""
    if gui and not has_display():
        raise LadybotError("--gui needs a display, and none is set (no DISPLAY or WAYLAND_DISPLAY); "
                           "run headless without --gui, or under xvfb-run")
    client = pb.connect(pb.GUI if gui else pb.DIRECT)
    if client < 0:
        raise LadybotError("PyBullet could not open its " + ("GUI" if gui else "physics server"))
    pb.resetSimulation(physicsClientId=client)
    pb.setGravity(0, 0, GRAVITY, physicsClientId=client)
    pb.setPhysicsEngineParameter(
        fixedTimeStep=DT, numSubSteps=0, numSolverIterations=SOLVER_ITERATIONS,
        deterministicOverlappingPairs=DETERMINISTIC_PAIRS, physicsClientId=client,
    )
    pb.configureDebugVisualizer(pb.COV_ENABLE_GUI, 0, physicsClientId=client)
    return client


def static_box(client: int, half: tuple[float, float, float], pos, rgba) -> int:
    """A mass-0 (static) box body with half extents ``half`` [m] centred at ``pos`` (3,)."""
    col = pb.createCollisionShape(pb.GEOM_BOX, halfExtents=half, physicsClientId=client)
    vis = pb.createVisualShape(pb.GEOM_BOX, halfExtents=half, rgbaColor=rgba, physicsClientId=client)
    return pb.createMultiBody(0.0, col, vis, pos, physicsClientId=client)


@dataclass(frozen=True)
class StaticBodies:
    """Body ids of the static cell."""

    pedestal: int
    table: int
    belt: int
    floor: int


def add_static_bodies(client: int) -> StaticBodies:
    """Pedestal (top flush with z = 0), table (top 5 mm below the belt), belt (top at z = 0),
    floor."""
    leg = PEDESTAL_HEIGHT
    pedestal = static_box(client, (0.12, 0.12, leg / 2), (0, 0, -leg / 2), (0.3, 0.3, 0.32, 1))
    table = static_box(
        client, (0.32, 0.55, (leg - 0.005) / 2), (0.52, 0, -0.005 - (leg - 0.005) / 2),
        (0.55, 0.42, 0.3, 1),
    )
    belt = static_box(client, (0.26, 0.48, 0.0025), (0.52, 0, -0.0025), (0.12, 0.12, 0.12, 1))
    floor = static_box(client, (2.0, 2.0, 0.01), (0, 0, -leg - 0.01), (0.8, 0.8, 0.8, 1))
    return StaticBodies(pedestal, table, belt, floor)


def disconnect(client: int) -> None:
    """Disconnect ``client`` if it is still connected."""
    if pb.isConnected(client):
        pb.disconnect(physicsClientId=client)
