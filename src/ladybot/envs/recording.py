"""Videos of episodes through the environment: MP4 (H.264 by ``imageio-ffmpeg``'s bundled
ffmpeg binary, no system ffmpeg needed) or GIF. :func:`record_episode` records one episode of
any policy; ``ladybot grasp --record`` uses it through :func:`ladybot.experiments.grasp.record_grasp`.

An episode lasts 1.67 s of simulated time at most before the lift (frame 399 at 240 Hz), so
videos are slow motion: video frame j shows the simulation at time ``j / (fps * slowdown)``.
With ``duration_s`` the slowdown is chosen so that the whole episode fills exactly that many
seconds; the episode is then run twice with the same seed and options (the environment is
deterministic given both; the first run only measures its length, unrendered), and the
policy must be deterministic too (the paper's controller is) -- a different second run is
reported, not hidden (``frames_simulated`` vs ``frames_expected``).
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from ladybot.envs.policy import Policy, rollout
from ladybot.errors import LadybotError
from ladybot.io import atomic_write
from ladybot.sim.world import BOX_HALF_HEIGHT, FPS

VIDEO_FORMATS = (".mp4", ".gif")
MARKER_RADIUS = 0.012
"""Predicted-position markers [m], drawn on the predicted box's top face (as Figure 3)."""


def check_video_path(out: str | Path) -> Path:
    """``out`` as a path, refused (before any work) unless it ends in ``.mp4`` or ``.gif``, is not
    a folder, and its nearest existing parent is a writable folder (missing ones are made)."""
    out = Path(out)
    if out.suffix.lower() not in VIDEO_FORMATS:
        raise LadybotError(f"{out}: video format must be one of {', '.join(VIDEO_FORMATS)}")
    if out.is_dir():
        raise LadybotError(f"{out} is a folder: name a video file")
    parent = out.parent
    while not parent.exists() and parent != parent.parent:
        parent = parent.parent
    if not parent.is_dir() or not os.access(parent, os.W_OK | os.X_OK):
        raise LadybotError(f"{out}: cannot write a video under {parent} (not a writable folder)")
    return out


def write_gif(frames: Sequence[np.ndarray], out: str | Path, fps: float = 20.0) -> str:
    """Write (H, W, 3) uint8 frames as an animated GIF, looping; returns the path."""
    import imageio.v2 as imageio

    if not frames:
        raise LadybotError("no frames to record")
    out = Path(out)
    atomic_write(out, lambda p: imageio.mimsave(p, list(frames), format="GIF", duration=1.0 / fps, loop=0))
    return str(out)


def write_video(frames: Sequence[np.ndarray], out: str | Path, fps: float = 24.0) -> str:
    """Write (H, W, 3) uint8 frames to ``out``: ``.mp4`` (H.264, yuv420p; H and W must be even)
    or ``.gif``. Returns the path."""
    out = check_video_path(out)
    suffix = out.suffix.lower()
    if not frames:
        raise LadybotError("no frames to record")
    if not (np.isfinite(fps) and fps > 0):
        raise LadybotError(f"fps must be positive, got {fps}")
    if suffix == ".gif":
        return write_gif(frames, out, fps=fps)
    h, w = np.asarray(frames[0]).shape[:2]
    if h % 2 or w % 2:
        raise LadybotError(f"MP4 (yuv420p) needs an even frame size, got {w}x{h}")
    import imageio.v2 as imageio

    out.parent.mkdir(parents=True, exist_ok=True)
    writer = imageio.get_writer(out, format="FFMPEG", fps=fps, codec="libx264", pixelformat="yuv420p",
                                macro_block_size=2, ffmpeg_log_level="error")
    try:
        for f in frames:
            writer.append_data(np.asarray(f, dtype=np.uint8))
    finally:
        writer.close()
    return str(out)


def record_episode(
    env: Any, policy: Policy, out: str | Path, *, seed: int | None = None, options: dict | None = None,
    fps: float = 24.0, slowdown: float = 4.0, duration_s: float | None = None, hold: int = 1,
    markers: bool = True,
) -> dict:
    """Run one episode of ``policy`` in ``env`` (``render_mode="rgb_array"``) and write its video.

    fps: video frame rate; slowdown: video seconds per simulated second (4: four times slower
    than real time); duration_s: instead, stretch the whole episode (reset frame to last step) to
    exactly this many seconds of video (with ``seed`` None a seed is drawn from the env's
    generator, so both runs see the same sequence and noise). markers: show the policy's predicted position
    (its ``predicted`` attribute, as :class:`~ladybot.envs.policy.ControllerPolicy` keeps) as a
    white sphere. Returns path, video frames, fps, duration [s], slowdown, frames simulated,
    outcome and reason.
    """
    check_video_path(out)
    base = env.unwrapped
    if base.render_mode != "rgb_array":
        raise LadybotError("recording needs the env made with render_mode='rgb_array'")
    if not (np.isfinite(fps) and fps > 0):
        raise LadybotError(f"fps must be positive, got {fps}")
    if int(hold) < 1:
        raise LadybotError(f"hold must be >= 1 video frame, got {hold}")
    hold = int(hold)
    expected = None
    if duration_s is not None:
        if not (np.isfinite(duration_s) and duration_s > 0):
            raise LadybotError(f"duration_s must be positive, got {duration_s}")
        if seed is None:
            seed = int(base.np_random.integers(0, 2**31 - 1))
        dry = rollout(env, policy, seed=seed, options=options)
        expected = base.frame
        n_video = max(1, int(round(duration_s * fps)))
        start = expected - dry["steps"]
        wanted = np.rint(np.linspace(start, expected, -(-n_video // hold))).astype(int)
        slowdown = duration_s / max((expected - start) / FPS, 1e-9)
    elif not (np.isfinite(slowdown) and slowdown > 0):
        raise LadybotError(f"slowdown must be positive, got {slowdown}")
    frames: list[np.ndarray] = []
    counts: dict[int, int] = {}
    if expected is not None:
        for f in wanted:
            counts[int(f)] = counts.get(int(f), 0) + 1
    per_image = hold * FPS / (fps * slowdown)  # simulated frames per rendered image
    state = {"start": None, "emitted": 0}

    def on_step(e: Any, obs: dict, info: dict) -> None:
        k = base.frame
        if expected is not None:
            n = counts.get(k, 0)
        else:  # image j shows simulated frame start + j * per_image
            if state["start"] is None:
                state["start"] = k
            n = int(np.floor((k - state["start"]) / per_image + 1e-9)) + 1 - state["emitted"]
            state["emitted"] += n
        if n <= 0:
            return
        pred = getattr(policy, "predicted", None) if markers else None
        lift = [0.0, 0.0, BOX_HALF_HEIGHT + MARKER_RADIUS]
        pts = np.zeros((0, 3)) if pred is None else np.asarray(pred, float).reshape(1, 3) + lift
        base.scene.set_markers(pts, radius=MARKER_RADIUS)
        frames.extend([e.render()] * (n * hold))

    r = rollout(env, policy, seed=seed, options=options, on_step=on_step)
    base.scene.set_markers(np.zeros((0, 3)))
    simulated = base.frame
    if expected is not None:  # exactly n_video frames (a shorter second run: its last image held)
        frames = (frames + [frames[-1]] * n_video)[:n_video]
    path = write_video(frames, out, fps)
    return {"path": path, "video_frames": len(frames), "fps": fps, "duration_s": len(frames) / fps,
            "slowdown": float(slowdown), "frames_simulated": simulated, "frames_expected": expected,
            "outcome": r["outcome"], "reason": r["reason"], "sequence": r["sequence"]}
