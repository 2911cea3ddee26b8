"""Hand-action reports: Table 7 beside the paper's, per-instruction rows, Figure 4."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ladybot.data.fphab import PARENTS, POSE_DIM, leave_one_subject_out, load_fphab
from ladybot.errors import LadybotError
from ladybot.evaluation.metrics import pose_errors
from ladybot.io import write_figure
from ladybot.language.instructions import load_bags
from ladybot.predictors.network import open_run
from ladybot.report import paper
from ladybot.training.runs import RUN_INDEX, read_config
from ladybot.windows.base import WindowSpec
from ladybot.windows.hands import _assemble, hand_window_batch, usable_sequences

FIGURE_FRAMES = (20, 30, 40, 50)
"""Frames Figure 4 predicts from the window of frames 0-19."""


VARIANT_ROWS = (("bag", "w instruction bag"), ("no-bag", "w/o instruction bag"),
                ("no-language", "not using language"))

RECOGNITION_NOTE = (
    "Recognition is given by the instruction: every test window is scored with its own action's "
    "words, as in the paper, so a model that follows the words recognises 100 % whatever the hand "
    "does. The row \"control: other action's words\" scores each window under the OTHER action's "
    "canonical instruction: its recognition is the share of windows where the pick is still the "
    "window's own action (0 when the words alone decide), its pose error that of the window's own "
    "hand under the wrong words. The hand task has no refusal of its own: its runs always name one "
    "of the two actions (refusal is the grounded table-top variant's)."
)
UNIT_NOTE = (
    "Pose error: MPJPE, the mean over the 21 joints of the Euclidean distance between the "
    "predicted absolute joint (reference wrist at frame k + predicted offset) and the true joint "
    "at frame k + L, averaged over the test windows of a fold (each class's rows, then the two "
    "classes), in millimetres per joint; ± is the sample standard deviation over the "
    "leave-one-subject-out folds. The paper prints its errors as \"m\" (\"about 0.44 m per "
    "joint\"); that cannot be metres for a hand (wrist to middle fingertip is about 0.18 m, "
    "and a 1.03 s look-ahead moves a joint by a few tens of centimetres at most), so the "
    "paper's unit is unknown and its error column is shown as printed, not converted."
)


def _cell(d: dict | None) -> str:
    if d is None:
        return "–"
    pose = "refused" if d["pose_error_mm"] is None else f"{d['pose_error_mm']:.1f} ± {d['pose_error_mm_std']:.1f}"
    return f"{d['recognition']:.3f} ± {d['recognition_std']:.3f} / {pose}"


def table7(results_by_variant: dict[str, dict]) -> str:
    """Table 7: recognition ↑ / pose error (mm per joint) ↓, ours beside the paper's."""
    lines = [
        "| | Canonical (ours) | Canonical (paper) | Noncanonical (ours) | Noncanonical (paper) |",
        "|---|---|---|---|---|",
    ]
    for v, name in VARIANT_ROWS:
        res = results_by_variant.get(v)
        ref = paper.TABLE7.get(v, {})
        t7 = res["table7"] if res else {}
        nonc = t7.get("noncanonical") if v != "no-language" else None
        pc = ref.get("canonical")
        pn = ref.get("noncanonical")
        lines.append(
            f"| {name} | {_cell(t7.get('canonical'))} | "
            f"{f'{pc[0]:.4f} / {pc[1]:.4f}' if pc else '–'} | {_cell(nonc)} | "
            f"{f'{pn[0]:.4f} / {pn[1]:.4f}' if pn else '–'} |")
    first = next(iter(results_by_variant.values()), None)
    if first is not None:
        cv, still = first["reference"]["constant_velocity"], first["reference"]["last_pose"]
        lines.append(f"| constant velocity (reference) | – / {cv['pose_error_mm']:.1f} ± "
                     f"{cv['pose_error_mm_std']:.1f} | | | |")
        lines.append(f"| last pose held (reference) | – / {still['pose_error_mm']:.1f} ± "
                     f"{still['pose_error_mm_std']:.1f} | | | |")
    return "\n".join(lines)


def rows_table(result: dict) -> str:
    """Every instruction's row of one variant (means ± std over folds)."""
    lines = ["| class | id | instruction | recognition ↑ | pose error (mm) ↓ | n |",
             "|---|---|---|---|---|---|"]
    for r in result["rows"]:
        lines.append(f"| {r['class']} | {r['instruction_id']} | {r['instruction']} | "
                     f"{r['recognition']:.3f} ± {r['recognition_std']:.3f} | "
                     + ("refused" if r["pose_error_mm"] is None else f"{r['pose_error_mm']:.1f} ± {r['pose_error_mm_std']:.1f}")
                     + f" | {r['n']} |")
    return "\n".join(lines)


def hands_report(results_by_variant: dict[str, dict], figure: str | None = None) -> str:
    """The hand section of the report: Table 7, the per-instruction rows, references."""
    first = next(iter(results_by_variant.values()))["config"]
    parts = [
        "## Hand actions: recognition and pose prediction (Table 7)",
        "",
        f"Leave-one-subject-out over subjects {', '.join(map(str, first['subjects']))}; data hash "
        f"`{first['data_hash'][:12]}`; window {first['window']['window']} frames, look-ahead "
        f"{first['window']['lookahead_min']}..{first['window']['lookahead_max']} frames at "
        f"{first['window']['fps']:g} fps; evaluation seed {first['eval_seed']}.",
        "",
        "**Table 7.** Action recognition success rate ↑ / pose prediction error (mm per joint) ↓, "
        "mean ± std over folds; the paper's cells as printed (its error unit: see the note).",
        "",
        table7(results_by_variant),
        "",
        UNIT_NOTE,
        "",
        RECOGNITION_NOTE,
        "",
    ]
    extra = {g for r in results_by_variant.values() for g in r["table7"]} - {
        "canonical", "noncanonical"}
    if extra:
        parts += ["| variant | " + " | ".join(sorted(extra)) + " |",
                  "|---|" + "---|" * len(extra)]
        for v, r in results_by_variant.items():
            parts.append(f"| {v} | " + " | ".join(_cell(r["table7"].get(g))
                                                  for g in sorted(extra)) + " |")
        parts += ["", "_paraphrase: sentences in neither of Table 6's columns "
                  "(`ladybot.tasks.hands.PARAPHRASES`); file: a user's instruction file._", ""]
    for v, r in results_by_variant.items():
        c = r["config"]
        epochs = ", ".join(f"{f['fold']}: {f['epochs']}" for f in c["folds"])
        parts += [f"### {v}", "",
                  f"_Run `{c['run']}`: profile {c['profile']} (lr {c['lr']:g}, λ {c['lam']:g}, "
                  f"{c['epochs']} epochs; finished epochs per fold {epochs}), seed {c['seed']}, "
                  f"encoder {c['encoder'] or 'none'}._", "", rows_table(r), ""]
    if figure:
        parts += [f"![Figure 4]({figure})", ""]
    return "\n".join(parts)


# --------------------------------------------------------------------------- Figure 4


def _draw_hand(ax, joints: np.ndarray, color: str, alpha: float = 1.0, label: str | None = None,
               lw: float = 1.5) -> None:
    """3-D skeleton of ``joints (21, 3)`` (mm) along :data:`hands.PARENTS`."""
    for c, p in enumerate(PARENTS):
        if p >= 0:
            ax.plot(*joints[[p, c]].T, color=color, alpha=alpha, lw=lw,
                    label=label if c == 1 else None)
    ax.scatter(*joints.T, color=color, alpha=alpha, s=4)


def _open_figure_fold(run_dir: Path, fold: int | str | None, action: str, device: str, encoder):
    """The run's index, the fold to draw (default: the first trained) and its loaded network."""
    info = read_config(run_dir, RUN_INDEX)
    fold = str(info["folds"][0] if fold is None else fold)
    if fold not in info["folds"]:
        raise LadybotError(f"{run_dir}: fold {fold} is not trained (folds: {', '.join(info['folds'])})")
    if action not in info["classes"]:
        raise LadybotError(f"unknown action {action!r} (choose from {', '.join(info['classes'])})")
    lr = open_run(run_dir / f"fold-{fold}", "hands", device, encoder=encoder, fold_record={"test_subject": int(fold)})
    return info, fold, lr


def _figure_sequence(data: str | Path, info: dict, fold: str, action: str, sequence: int, wcfg: WindowSpec):
    """The held-out subject's ``sequence``-th ``action`` sequence long enough for every figure
    frame, and those of ``FIGURE_FRAMES`` within the run's look-ahead."""
    ds = load_fphab(data, tuple(info["classes"]))
    _, test = leave_one_subject_out(ds, int(fold))
    k = wcfg.window - 1
    frames = np.array([f for f in FIGURE_FRAMES if 1 <= f - k <= wcfg.lookahead_max])
    seqs = [s for s in test.sequences if s.action == action and s.joints.shape[0] > frames.max()]
    usable_sequences(seqs, wcfg)
    if not 0 <= sequence < len(seqs):
        raise LadybotError(f"subject {fold} has {len(seqs)} {action} sequences of "
                           f"{frames.max() + 1}+ frames; sequence {sequence} is out of range")
    return seqs[sequence], frames


def _draw_figure4(window_mm: np.ndarray, pred: np.ndarray, true: np.ndarray, p, err: np.ndarray,
                  frames: np.ndarray, classes: tuple[str, ...]):
    """Figure 4's panels: five input frames faded in, then the true and predicted hand at each
    figure frame, all on one cube of axes (millimetres). Returns the figure, without its title."""
    import matplotlib.pyplot as plt

    k = window_mm.shape[0] - 1
    pts = np.concatenate([window_mm.reshape(-1, 3), pred.reshape(-1, 3), true.reshape(-1, 3)])
    centre, half = (pts.max(0) + pts.min(0)) / 2, (pts.max(0) - pts.min(0)).max() / 2 + 10
    fig = plt.figure(figsize=(3.2 * (frames.size + 1), 3.6))
    ax = fig.add_subplot(1, frames.size + 1, 1, projection="3d")
    shown = np.linspace(0, k, 5).round().astype(int)
    for j, f in enumerate(shown):
        _draw_hand(ax, window_mm[f], "0.35", alpha=0.25 + 0.75 * j / (len(shown) - 1),
                   label="input" if j == len(shown) - 1 else None, lw=1.0)
    ax.set_title(f"input: frames 0–{k}", fontsize=9)
    axes = [ax]
    for i, f in enumerate(frames):
        ax = fig.add_subplot(1, frames.size + 1, i + 2, projection="3d")
        _draw_hand(ax, true[i], "tab:green", label="true")
        _draw_hand(ax, pred[i], "tab:red", label="predicted")
        ci = int(p.choice[i])
        ax.set_title(f"frame {f}: {classes[ci]} {p.probs[i, ci]:.2f}\nMPJPE {err[i]:.1f} mm",
                     fontsize=9)
        axes.append(ax)
    for ax in axes:
        ax.set_xlim(centre[0] - half, centre[0] + half)
        ax.set_ylim(centre[1] - half, centre[1] + half)
        ax.set_zlim(centre[2] - half, centre[2] + half)
        ax.tick_params(labelsize=5)
        ax.set_xlabel("x (mm)", fontsize=6)
        ax.set_ylabel("y (mm)", fontsize=6)
        ax.set_zlabel("z (mm)", fontsize=6)
    axes[1].legend(fontsize=6, loc="upper left")
    return fig


def figure4(
    run_dir: str | Path,
    data: str | Path,
    out_png: str | Path,
    fold: int | str | None = None,
    action: str = "toast_wine",
    sequence: int = 0,
    instruction: str | None = None,
    device: str = "auto",
    encoder=None,
) -> dict:
    """Figure 4: the input window (frames 0-19) and the predicted hand at frames 20, 30, 40, 50
    beside the true one, for a test sequence of ``fold``'s held-out subject.

    sequence: index among that subject's ``action`` sequences with 51+ frames. instruction:
    defaults to the action's canonical one. Returns the recognised action, its score, the
    per-frame scores and MPJPE (mm) and the PNG path.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    run_dir = Path(run_dir)
    info, fold, lr = _open_figure_fold(run_dir, fold, action, device, encoder)
    wcfg = WindowSpec(**info["window"])
    seq, frames = _figure_sequence(data, info, fold, action, sequence, wcfg)
    k = wcfg.window - 1
    classes = tuple(info["classes"])
    ks = np.full(frames.size, k)
    Ls = frames - k
    x, target, ref = hand_window_batch(seq.joints, ks, Ls, wcfg.window)
    w = _assemble(x, target, ref, np.full(frames.size, classes.index(action)), len(classes),
                  np.zeros(frames.size), ks, Ls, wcfg.fps)
    text = instruction or load_bags("hands").canonical[action]
    p = lr.predict(w, lr.embed([text])[0])
    pred = (w.anchor[:, 0] + p.offset).reshape(-1, 21, 3) * 1000.0
    true = seq.joints[frames] * 1000.0
    window_mm = seq.joints[: k + 1] * 1000.0
    err = pose_errors(pred.reshape(-1, POSE_DIM), true.reshape(-1, POSE_DIM))
    mean_probs = p.probs.mean(axis=0)
    recognised = classes[int(mean_probs.argmax())]

    fig = _draw_figure4(window_mm, pred, true, p, err, frames, classes)
    fig.suptitle(f"\"{text}\" → recognised {recognised} (score {mean_probs.max():.2f}); "
                 f"subject {fold}, {action} sequence {seq.name}, {info['train']['language']['variant']}",
                 fontsize=10)
    fig.tight_layout()
    out = Path(out_png)
    write_figure(out, fig, dpi=110)
    plt.close(fig)
    return {
        "png": str(out), "instruction": text, "recognised": recognised,
        "score": float(mean_probs.max()), "frames": frames.tolist(),
        "scores": p.probs.tolist(), "pose_error_mm": err.tolist(), "fold": fold,
        "sequence": seq.name,
    }

