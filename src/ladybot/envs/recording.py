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

import io
import re
import subprocess
import tempfile
from collections.abc import Sequence
from fractions import Fraction
from pathlib import Path
from typing import Any

import numpy as np

from ladybot.envs.policy import Policy, rollout
from ladybot.errors import LadybotError
from ladybot.io import atomic_write, check_output_path
from ladybot.sim.world import BOX_HALF_HEIGHT, FPS

VIDEO_FORMATS = (".mp4", ".gif")
MARKER_RADIUS = 0.012
"""Predicted-position markers [m], drawn on the predicted box's top face (as Figure 3)."""


def check_video_path(out: str | Path) -> Path:
    """``out`` as a path, refused (before any work) unless it ends in ``.mp4`` or ``.gif``, is not
    a folder, and its nearest existing parent is a folder a file can be created in (missing
    ones are made when the video is written)."""
    return check_output_path(out, "video", VIDEO_FORMATS)


def _frames(frames: Sequence[np.ndarray], fps: float) -> list[np.ndarray]:
    if not frames:
        raise LadybotError("no frames to record")
    if not (np.isfinite(fps) and fps > 0):
        raise LadybotError(f"fps must be positive, got {fps}")
    out = [np.ascontiguousarray(f, dtype=np.uint8) for f in frames]
    if out[0].ndim != 3 or out[0].shape[2] != 3 or any(f.shape != out[0].shape for f in out):
        raise LadybotError(f"frames must all be (H, W, 3) uint8, got {out[0].shape} first")
    return out


def _failed(out: Path, e: BaseException) -> LadybotError:
    """One line for a writer's failure (a full disk, a read-only folder, a writer that died)."""
    text = str(e).strip()
    reason = getattr(e, "strerror", None) or (text.splitlines()[0] if text else type(e).__name__)
    return LadybotError(f"{out}: the video could not be written ({reason}); no file was left")


def write_gif(frames: Sequence[np.ndarray], out: str | Path, fps: float = 20.0) -> str:
    """Write (H, W, 3) uint8 frames as an animated GIF, looping, atomically; returns the path."""
    import imageio.v2 as imageio

    frames = _frames(frames, fps)
    out = Path(out)
    buf = io.BytesIO()  # encoded in memory: a full disk fails the one plain write below, not the encoder
    imageio.mimsave(buf, frames, format="GIF", duration=1.0 / fps, loop=0)
    try:
        atomic_write(out, lambda p: p.write_bytes(buf.getvalue()))
    except (OSError, RuntimeError, ValueError) as e:
        raise _failed(out, e) from e
    return str(out)


def _ffmpeg_mp4(frames: list[np.ndarray], path: Path, fps: float) -> None:
    """Encode ``frames`` as H.264 (yuv420p, crf 25) into the MP4 ``path`` with the ffmpeg binary
    that ``imageio-ffmpeg`` bundles. ffmpeg's own messages are kept out of the terminal; its
    failure (it died, a broken pipe, a non-zero exit, a file with no index) is a LadybotError
    naming ffmpeg's last line."""
    import imageio_ffmpeg

    h, w = frames[0].shape[:2]
    cmd = [imageio_ffmpeg.get_ffmpeg_exe(), "-y", "-f", "rawvideo", "-vcodec", "rawvideo", "-s", f"{w}x{h}",
           "-pix_fmt", "rgb24", "-r", str(Fraction(fps).limit_denominator()), "-i", "-", "-an",
           "-vcodec", "libx264", "-pix_fmt", "yuv420p", "-crf", "25", "-v", "error", "-f", "mp4", str(path)]
    with tempfile.TemporaryFile() as log:
        # its own session: a Ctrl-C reaches this process, which stops ffmpeg (below)
        p = subprocess.Popen(cmd, stdin=subprocess.PIPE, stdout=subprocess.DEVNULL, stderr=log,
                             start_new_session=True)
        try:
            try:
                for f in frames:
                    p.stdin.write(f.tobytes())
                p.stdin.close()
            except BrokenPipeError:  # ffmpeg stopped early: its exit status and log say why
                pass
            code = p.wait()
        finally:
            if p.poll() is None:
                p.kill()
                p.wait()
        if code != 0:
            log.seek(0)
            lines = [ln.strip() for ln in log.read().decode("utf-8", "replace").splitlines() if ln.strip()]
            last = re.sub(r"^\[[^\]]*\]\s*", "", lines[-1]) if lines else f"exit status {code}"
            raise LadybotError(f"ffmpeg failed: {last}")
    _check_mp4(path)


def _check_mp4(path: Path) -> None:
    """Refuse an MP4 whose top-level boxes do not add up to the file (cut short) or that lacks
    its index (``moov``) or data (``mdat``)."""
    size = path.stat().st_size
    kinds, pos = set(), 0
    with open(path, "rb") as f:
        while pos < size:
            f.seek(pos)
            head = f.read(16)
            if len(head) < 8:
                break
            n, kind = int.from_bytes(head[:4], "big"), head[4:8]
            if n == 1 and len(head) == 16:
                n = int.from_bytes(head[8:16], "big")
            elif n == 0:
                n = size - pos
            if n < 8:
                break
            kinds.add(kind)
            pos += n
    if pos != size or not {b"moov", b"mdat"} <= kinds:
        raise LadybotError("ffmpeg wrote an incomplete MP4 (cut short)")


def write_video(frames: Sequence[np.ndarray], out: str | Path, fps: float = 24.0) -> str:
    """Write (H, W, 3) uint8 frames to ``out``: ``.mp4`` (H.264, yuv420p; H and W must be even)
    or ``.gif``, through a temporary file renamed onto ``out`` only once the whole video is
    written. Any failure of the writer is a one-line LadybotError and leaves no file. Returns
    the path."""
    out = check_video_path(out)
    frames = _frames(frames, fps)
    if out.suffix.lower() == ".gif":
        return write_gif(frames, out, fps=fps)
    h, w = frames[0].shape[:2]
    if h % 2 or w % 2:
        raise LadybotError(f"MP4 (yuv420p) needs an even frame size, got {w}x{h}")
    try:
        atomic_write(out, lambda p: _ffmpeg_mp4(frames, p, fps), keep_suffix=True)
    except (LadybotError, OSError) as e:
        raise _failed(out, e) from e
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
