"""Generated hand sequences in the F-PHAB layout: a 21-joint kinematic hand and its motions.

Hand model (generator). A right hand of 21 joints. Hand frame: e1 distal (wrist towards the
middle finger), e2 radial (towards the thumb), e3 = e1 x e2 dorsal; the palm faces -e3. The
four finger MCPs sit at fixed offsets from the wrist (carpals + metacarpals); each finger is a
planar chain of three phalanges (proximal, middle, distal), spread in the palm plane by an
abduction angle and flexed towards the palm by the cumulative MCP/PIP/DIP angles. The thumb
starts at its CMC joint (F-PHAB's TMCP) with an abduction angle in the palm plane and an
opposition angle towards the palm, and flexes its three bones across the palm. Bone lengths
are an adult's (middle finger 4.7/2.9/2.1 cm, wrist to middle tip about 18 cm) times a
per-subject scale. Joints come from forward kinematics of the wrist position, the wrist
orientation (yaw, pitch, roll) and 21 shape angles; Gaussian sensor noise is added afterwards,
so bone lengths are constant within a sequence apart from the noise.

Motions (world frame: x forward towards the partner, y to the subject's left, z up). Every
action starts from a common rest pose with a common half-curled hand and raises the hand with
the same distributions of speed, amplitude and orientation; only after a divergence time
(30-45 % of the sequence by default) do hand shape, orientation and path depart: a high five
opens the hand, turns the palm forward (fingers up) and pushes up and forward to meet the
partner's hand; a toast wine closes the fingers around a 7 cm glass (flexion from the chord
geometry of the cylinder, thumb opposed, thumb side up), lifts less and extends forward, with
a brief forward tilt of the wrist at the clink. Per subject: hand size, rest pose and style;
per sequence: length (60-150 frames at 30 fps), start pose, amplitudes, timing, a slow sway
and sensor noise. Two other F-PHAB actions (open_juice_bottle, pour_milk) exercise filtering.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from ladybot.data.fphab import (
    ACTIONS,
    ANNOTATION_DIR,
    BONES,
    DISTRACTOR_ACTIONS,
    FINGER_CHAINS,
    FPS,
    N_JOINTS,
    POSE_DIM,
    SKELETON_FILE,
    HandSummary,
)
from ladybot.errors import LadybotError

GENERATED_ACTIONS: tuple[str, ...] = ACTIONS + DISTRACTOR_ACTIONS
"""Every action the generator has a motion for."""

# --------------------------------------------------------------------------- hand model

# Hand frame offsets (metres, scale 1): e1 distal, e2 radial, e3 dorsal.
_THUMB_CMC = np.array([0.026, 0.024, -0.010])
_FINGER_MCP = np.array([
    [0.078, 0.024, 0.0],    # index
    [0.080, 0.004, 0.0],    # middle
    [0.075, -0.014, 0.0],   # ring
    [0.068, -0.030, 0.0],   # pinky
])  # fmt: skip
_PHALANGES = np.array([
    [0.044, 0.032, 0.026],  # thumb: metacarpal, proximal, distal
    [0.043, 0.025, 0.019],  # index: proximal, middle, distal
    [0.047, 0.029, 0.021],  # middle
    [0.044, 0.027, 0.020],  # ring
    [0.035, 0.020, 0.018],  # pinky
])  # fmt: skip

# Shape vector (21 angles, radians): [0:12] finger flexion (index..pinky) x (MCP, PIP, DIP),
# [12:16] finger abduction (+ towards the thumb), [16] thumb abduction in the palm plane,
# [17] thumb opposition towards the palm, [18:21] thumb flexion (CMC, MCP, IP).
N_SHAPE = 21
_FLEX, _ABD, _TH_A, _TH_O, _TH_FLEX = slice(0, 12), slice(12, 16), 16, 17, slice(18, 21)

_GLASS_RADIUS = 0.035  # 7 cm glass
_FINGER_HALF_THICKNESS = 0.009


def _shape(flex, abd, th_a: float, th_o: float, th_flex) -> np.ndarray:
    return np.concatenate(
        [np.asarray(flex, float).ravel(), np.asarray(abd, float), [th_a, th_o],
         np.asarray(th_flex, float)]
    )


SHAPE_REST = _shape(
    [[0.45, 0.60, 0.35], [0.48, 0.62, 0.36], [0.52, 0.66, 0.38], [0.58, 0.70, 0.40]],
    [0.10, 0.0, -0.08, -0.18], 0.55, 0.45, [0.15, 0.25, 0.20],
)
"""Common half-curled hand both actions start from."""

SHAPE_OPEN = _shape(
    [[0.02, 0.05, 0.03]] * 4, [0.20, 0.02, -0.14, -0.30], 0.95, 0.10, [0.0, 0.05, 0.05]
)
"""Open flat hand of a high five."""


def grip_shape(scale: float = 1.0, radius: float = _GLASS_RADIUS) -> np.ndarray:
    """Hand shape (21,) holding a cylinder of ``radius`` (m) for a hand of ``scale``.

    The phalanges are chords of the circle of radius ``radius`` + finger half-thickness,
    starting tangent to the palm: MCP = g1/2, PIP = (g1+g2)/2, DIP = (g2+g3)/2 with
    g = 2 asin(l / 2R) the angle each bone subtends. The thumb is opposed.
    """
    r = radius + _FINGER_HALF_THICKNESS * scale
    g = 2.0 * np.arcsin(np.minimum(_PHALANGES[1:] * scale / (2.0 * r), 0.99))  # (4, 3)
    flex = np.stack([g[:, 0] / 2, (g[:, 0] + g[:, 1]) / 2, (g[:, 1] + g[:, 2]) / 2], axis=1)
    return _shape(flex, [0.05, 0.0, -0.05, -0.10], 0.30, 1.35, [0.0, 0.35, 0.35])


def euler_to_matrix(yaw: np.ndarray, pitch: np.ndarray, roll: np.ndarray) -> np.ndarray:
    """R = Rz(yaw) Ry(pitch) Rx(roll); angles (T,) rad -> (T, 3, 3), columns = e1, e2, e3."""
    cy, sy = np.cos(yaw), np.sin(yaw)
    cp, sp = np.cos(pitch), np.sin(pitch)
    cr, sr = np.cos(roll), np.sin(roll)
    R = np.empty(np.shape(yaw) + (3, 3))
    R[..., 0, 0] = cy * cp
    R[..., 0, 1] = cy * sp * sr - sy * cr
    R[..., 0, 2] = cy * sp * cr + sy * sr
    R[..., 1, 0] = sy * cp
    R[..., 1, 1] = sy * sp * sr + cy * cr
    R[..., 1, 2] = sy * sp * cr - cy * sr
    R[..., 2, 0] = -sp
    R[..., 2, 1] = cp * sr
    R[..., 2, 2] = cp * cr
    return R


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def hand_forward_kinematics(
    wrist: np.ndarray, rotation: np.ndarray, shape: np.ndarray, scale: float = 1.0
) -> np.ndarray:
    """Joint positions of the hand model.

    wrist: (T, 3) m; rotation: (T, 3, 3) hand frame in world (columns e1 distal, e2 radial,
    e3 dorsal); shape: (T, 21) angles (see SHAPE_REST); scale: hand size factor.
    Returns (T, 21, 3) m in the F-PHAB joint order.
    """
    wrist = np.asarray(wrist, float)
    T = wrist.shape[0]
    e1, e2, e3 = rotation[:, :, 0], rotation[:, :, 1], rotation[:, :, 2]
    palm = -e3
    out = np.empty((T, N_JOINTS, 3))
    out[:, 0] = wrist

    def local(v: np.ndarray) -> np.ndarray:  # hand-frame offset (3,) -> world (T, 3)
        return scale * (v[0] * e1 + v[1] * e2 + v[2] * e3)

    # thumb
    a, o = shape[:, _TH_A, None], shape[:, _TH_O, None]
    u = np.cos(a) * e1 + np.sin(a) * e2
    d0 = np.cos(o) * u + np.sin(o) * palm
    c = np.cos(o) * -e2 + np.sin(o) * e1 + 0.3 * palm  # bends across / around the palm
    b = _unit(c - np.sum(c * d0, axis=1, keepdims=True) * d0)
    chain = FINGER_CHAINS[0]
    pos = wrist + local(_THUMB_CMC)
    out[:, chain[0]] = pos
    phi = np.cumsum(shape[:, _TH_FLEX], axis=1)
    for k in range(3):
        pos = pos + scale * _PHALANGES[0, k] * (np.cos(phi[:, k, None]) * d0
                                                 + np.sin(phi[:, k, None]) * b)
        out[:, chain[k + 1]] = pos
    # fingers
    flex = shape[:, _FLEX].reshape(T, 4, 3)
    for f in range(4):
        chain = FINGER_CHAINS[f + 1]
        pos = wrist + local(_FINGER_MCP[f])
        out[:, chain[0]] = pos
        ab = shape[:, _ABD][:, f, None]
        uf = np.cos(ab) * e1 + np.sin(ab) * e2
        phi = np.cumsum(flex[:, f], axis=1)
        for k in range(3):
            pos = pos + scale * _PHALANGES[f + 1, k] * (np.cos(phi[:, k, None]) * uf
                                                         + np.sin(phi[:, k, None]) * palm)
            out[:, chain[k + 1]] = pos
    return out


def bone_lengths(joints: np.ndarray) -> np.ndarray:
    """(..., 21, 3) -> (..., 20) length of each bone in :data:`BONES`."""
    p = np.array([b[0] for b in BONES])
    c = np.array([b[1] for b in BONES])
    return np.linalg.norm(joints[..., c, :] - joints[..., p, :], axis=-1)


# --------------------------------------------------------------------------- generator


@dataclass(frozen=True)
class HandGenConfig:
    """Settings of the generated hand data (SI units; frames at ``fps``).

    diverge: range of the fraction of the sequence after which the actions' hand shape,
    orientation and path depart from the common raise. empty_files: write one empty
    skeleton.txt per subject (as in the real data), among the requested actions.
    """

    subjects: int = 6
    sequences_per_action: int = 20
    seed: int = 0
    fps: int = FPS
    frames: tuple[int, int] = (60, 150)
    noise_std: float = 0.002
    hand_scale: tuple[float, float] = (0.88, 1.12)
    diverge: tuple[float, float] = (0.30, 0.45)
    actions: tuple[str, ...] = ACTIONS
    distractor_actions: tuple[str, ...] = DISTRACTOR_ACTIONS
    distractor_sequences: int = 3
    empty_files: bool = True

    def __post_init__(self) -> None:
        lo, hi = self.frames
        checks = [
            (self.subjects >= 1, f"subjects must be >= 1, got {self.subjects}"),
            (self.sequences_per_action >= 1,
             f"sequences_per_action must be >= 1, got {self.sequences_per_action}"),
            (self.distractor_sequences >= 0,
             f"distractor_sequences must be >= 0, got {self.distractor_sequences}"),
            (self.fps > 0, f"fps must be > 0, got {self.fps}"),
            (2 <= lo <= hi, f"frames must be a range 2 <= lo <= hi, got {self.frames}"),
            (self.noise_std >= 0, f"noise_std must be >= 0, got {self.noise_std}"),
            (0 < self.hand_scale[0] <= self.hand_scale[1],
             f"hand_scale must be a positive range, got {self.hand_scale}"),
            (0.05 <= self.diverge[0] <= self.diverge[1] <= 0.7,
             f"diverge must be a range within [0.05, 0.7], got {self.diverge}"),
            (len(self.actions) >= 1, "at least one action is needed"),
        ]
        for ok, msg in checks:
            if not ok:
                raise LadybotError(f"hand generator: {msg}")
        for a in self.actions + self.distractor_actions:
            if a not in GENERATED_ACTIONS:
                raise LadybotError(
                    f"hand generator: no motion for action {a!r} "
                    f"(known: {', '.join(GENERATED_ACTIONS)})"
                )


@dataclass(frozen=True)
class _Subject:
    scale: float
    rest: np.ndarray  # (3,) m
    shape_offset: np.ndarray  # (21,) rad
    amp: float
    handedness_yaw: float


def _smoothstep(x: np.ndarray) -> np.ndarray:
    x = np.clip(x, 0.0, 1.0)
    return x * x * (3.0 - 2.0 * x)


def _subject_style(cfg: HandGenConfig, subject: int) -> _Subject:
    rng = np.random.default_rng([cfg.seed, subject])
    return _Subject(
        scale=float(rng.uniform(*cfg.hand_scale)),
        rest=np.array([0.30, -0.20, 0.95]) + rng.normal(0.0, [0.03, 0.03, 0.04]),
        shape_offset=rng.normal(0.0, 0.04, N_SHAPE),
        amp=float(rng.uniform(0.9, 1.1)),
        handedness_yaw=float(rng.normal(0.0, 0.08)),
    )


def _sequence(
    cfg: HandGenConfig, subj: _Subject, action: str, rng: np.random.Generator
) -> np.ndarray:
    """One generated sequence (T, 21, 3) in metres, noise included."""
    T = int(rng.integers(cfg.frames[0], cfg.frames[1] + 1))
    s = np.linspace(0.0, 1.0, T)
    t = np.arange(T) / cfg.fps
    z = np.array([0.0, 0.0, 1.0])
    x = np.array([1.0, 0.0, 0.0])
    y = np.array([0.0, 1.0, 0.0])

    # --- common start: identical distributions for every action
    s_div = rng.uniform(*cfg.diverge)
    rest = subj.rest + rng.normal(0.0, 0.02, 3)
    rise_amp = subj.amp * rng.uniform(0.10, 0.20)
    rise_dir = _unit(np.array([0.35, 0.0, 1.0]) + rng.normal(0.0, 0.1, 3))
    s_rise = rng.uniform(s_div + 0.05, s_div + 0.30)
    w_rise = _smoothstep(s / s_rise)
    sway_amp = rng.uniform(0.002, 0.006, 3)
    sway_f = rng.uniform(0.3, 0.8, 3)
    sway_ph = rng.uniform(0.0, 2 * np.pi, 3)
    wrist = (rest + rise_amp * w_rise[:, None] * rise_dir
             + sway_amp * np.sin(2 * np.pi * sway_f * t[:, None] + sway_ph))
    yaw0 = subj.handedness_yaw + rng.normal(0.0, 0.08)
    pitch0 = rng.normal(0.10, 0.08)
    roll0 = rng.normal(0.75, 0.10)
    yaw = np.full(T, yaw0)
    pitch = pitch0 - rng.uniform(0.15, 0.35) * w_rise
    roll = np.full(T, roll0)
    shape0 = SHAPE_REST + subj.shape_offset + rng.normal(0.0, 0.04, N_SHAPE)
    shape = np.repeat(shape0[None], T, axis=0)

    # --- action part, after the divergence
    s_hit = min(s_div + rng.uniform(0.25, 0.40), 0.92)
    w = _smoothstep((s - s_div) / (s_hit - s_div))[:, None]
    w_turn = _smoothstep((s - s_div) / ((s_hit - s_div) * rng.uniform(0.6, 1.0)))
    retract = _smoothstep((s - s_hit) / (1.0 - s_hit))[:, None]
    grip = grip_shape(subj.scale) + subj.shape_offset * 0.5 + rng.normal(0.0, 0.02, N_SHAPE)
    extra_pitch = np.zeros(T)
    extra_roll = np.zeros(T)
    if action == "high_five":
        up, fwd = subj.amp * rng.uniform(0.12, 0.28), subj.amp * rng.uniform(0.12, 0.28)
        path = up * z + fwd * x + rng.normal(0.0, 0.03) * y
        wrist = wrist + w * path - retract * rng.uniform(0.02, 0.06) * x
        target = (rng.normal(0.0, 0.10), -np.pi / 2 + rng.normal(0.0, 0.12), rng.normal(0.0, 0.1))
        target_shape = SHAPE_OPEN + subj.shape_offset * 0.5 + rng.normal(0.0, 0.03, N_SHAPE)
    elif action == "toast_wine":
        up, fwd = subj.amp * rng.uniform(0.04, 0.14), subj.amp * rng.uniform(0.12, 0.28)
        path = up * z + fwd * x + rng.uniform(0.0, 0.06) * y
        wrist = wrist + w * path - retract * rng.uniform(0.02, 0.06) * x
        target = (rng.normal(0.0, 0.10), rng.normal(-0.05, 0.08), np.pi / 2 + rng.normal(0.0, 0.1))
        target_shape = grip
        extra_pitch = rng.uniform(0.14, 0.30) * np.exp(-(((s - s_hit) / 0.06) ** 2))  # clink
    elif action == "open_juice_bottle":
        wrist = wrist + w * (rng.uniform(0.05, 0.15) * x - 0.5 * rise_amp * z)
        target = (rng.normal(0.0, 0.1), rng.normal(0.0, 0.1), np.pi / 2)
        target_shape = grip
        extra_roll = 0.5 * np.sin(2 * np.pi * rng.uniform(0.8, 1.2) * t) * w[:, 0]  # twist
    else:  # pour_milk
        wrist = wrist + w * (rng.uniform(0.05, 0.15) * x + rng.uniform(0.0, 0.08) * z)
        target = (rng.normal(0.0, 0.1), rng.normal(0.0, 0.1), np.pi / 2)
        target_shape = grip
        pour = np.sin(np.pi * np.clip((s - s_div) / (1.0 - s_div), 0.0, 1.0)) ** 2
        extra_roll = rng.uniform(0.9, 1.3) * pour
    yaw = (1.0 - w_turn) * yaw + w_turn * target[0]
    pitch = (1.0 - w_turn) * pitch + w_turn * target[1] + extra_pitch
    roll = (1.0 - w_turn) * roll + w_turn * target[2] + extra_roll
    shape = shape + w_turn[:, None] * (target_shape - shape0)

    joints = hand_forward_kinematics(wrist, euler_to_matrix(yaw, pitch, roll), shape, subj.scale)
    if cfg.noise_std > 0:
        joints = joints + rng.normal(0.0, cfg.noise_std, joints.shape)
    return joints


_ROW_FMT = " ".join(["%d"] + ["%.4f"] * POSE_DIM)


def format_skeleton(joints: np.ndarray) -> str:
    """(T, 21, 3) metres -> skeleton.txt text (t = row index, millimetres, %.4f)."""
    mm = np.asarray(joints, float).reshape(-1, POSE_DIM) * 1000.0
    return "".join(_ROW_FMT % (i, *row) + "\n" for i, row in enumerate(mm.tolist()))


def generate_hands(config: HandGenConfig, out_dir: str | Path) -> HandSummary:
    """Write generated sequences in the F-PHAB layout under ``out_dir``.

    Writes ``out_dir/Hand_pose_annotation_v1/Subject_N/<action>/<seq>/skeleton.txt`` for the
    configured actions and distractor actions (sequence folders 1, 2, ...), an empty
    skeleton.txt per subject when ``empty_files``, and ``out_dir/ladybot_hands.json`` with the
    config. Deterministic: the same config gives byte-identical files. Refuses a non-empty
    ``Hand_pose_annotation_v1`` folder. Returns the summary of what it wrote.
    """
    out = Path(out_dir)
    if out.exists() and not out.is_dir():
        raise LadybotError(f"hand data output is not a folder: {out}")
    tree = out / ANNOTATION_DIR
    if tree.exists() and any(tree.iterdir()):
        raise LadybotError(f"{tree} already exists and is not empty; choose another --out")
    all_actions = tuple(dict.fromkeys(config.actions + config.distractor_actions))
    seqs = {a: 0 for a in all_actions}
    frames = {a: 0 for a in all_actions}
    per_subject: dict[int, int] = {}
    n_empty = 0
    for subject in range(1, config.subjects + 1):
        subj = _subject_style(config, subject)
        per_subject[subject] = 0
        for action in all_actions:
            n = (config.sequences_per_action if action in config.actions
                 else config.distractor_sequences)
            code = GENERATED_ACTIONS.index(action) + 1
            for q in range(1, n + 1):
                rng = np.random.default_rng([config.seed, subject, code, q])
                joints = _sequence(config, subj, action, rng)
                d = tree / f"Subject_{subject}" / action / str(q)
                d.mkdir(parents=True, exist_ok=True)
                (d / SKELETON_FILE).write_text(format_skeleton(joints), encoding="utf-8")
                seqs[action] += 1
                frames[action] += joints.shape[0]
                per_subject[subject] += 1
        if config.empty_files:
            action = config.actions[(subject - 1) % len(config.actions)]
            d = tree / f"Subject_{subject}" / action / str(config.sequences_per_action + 1)
            d.mkdir(parents=True, exist_ok=True)
            (d / SKELETON_FILE).write_text("", encoding="utf-8")
            n_empty += 1
    meta = {"generated_by": "ladybot.data.handgen.generate_hands", "not_fphab": True,
            "config": asdict(config)}
    (out / "ladybot_hands.json").write_text(json.dumps(meta, indent=2) + "\n", encoding="utf-8")
    return HandSummary(
        root=str(tree),
        subjects=tuple(range(1, config.subjects + 1)),
        sequences=seqs,
        frames=frames,
        sequences_per_subject=per_subject,
        skipped_empty=n_empty,
    )
