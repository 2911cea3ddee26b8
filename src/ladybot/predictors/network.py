"""One loaded run and one ``predict``: the network behind ``eval``, ``predict`` and the closed loop.

:func:`open_run` loads a run's config, weights and the encoder it was trained with (checked by
key and size); :meth:`LoadedRun.predict` runs the network on a batch of windows under one
instruction embedding; :meth:`LoadedRun.predict_one` answers one observed window.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from ladybot.errors import LadybotError
from ladybot.language.decisions import decide, run_grounder
from ladybot.training.runs import Run, load_run
from ladybot.windows.base import Windows, WindowSpec


@dataclass
class Prediction:
    """Model outputs on a batch of windows for one instruction."""

    probs: np.ndarray  # (B, S) selection probabilities
    choice: np.ndarray  # (B,) chosen slot
    offset: np.ndarray  # (B, D) predicted offset (m)


@torch.no_grad()
def predict(
    model: torch.nn.Module, windows: Windows, embedding: np.ndarray | None, device: torch.device,
    batch_size: int = 8192,
) -> Prediction:
    """Run ``model`` on all windows with one instruction embedding ``(E,)`` (or none)."""
    model.eval()
    probs, offs = [], []
    flat = windows.x.reshape(len(windows), -1)
    for i in range(0, len(windows), batch_size):
        pose = torch.from_numpy(flat[i : i + batch_size]).to(device)
        look = torch.from_numpy(windows.lookahead_s[i : i + batch_size]).to(device)
        emb = None
        if embedding is not None:
            emb = torch.from_numpy(np.asarray(embedding, np.float32)).to(device).expand(pose.shape[0], -1)
        logits, off = model.predict(pose, look, emb)
        probs.append(torch.softmax(logits, 1).cpu().numpy())
        offs.append(off.cpu().numpy())
    p = np.concatenate(probs)
    off = np.concatenate(offs).astype(np.float64)
    check_finite_output(p, off)
    return Prediction(p, p.argmax(1), off)


def check_finite_output(probs: np.ndarray, offset: np.ndarray) -> None:
    """Refuse NaN or infinite model outputs: they must never reach JSON, a table or the arm."""
    if not (np.all(np.isfinite(probs)) and np.all(np.isfinite(offset))):
        raise LadybotError("the model gave NaN or infinite outputs for these inputs (damaged weights or "
                           "inputs far outside the training data); nothing was written")


def run_encoder(run: Run, encoder_path: str | None = None, encoder=None):
    """The encoder a run was trained with (``encoder`` if given), checked by size and key.

    ``None`` for a run without language. A different embedding size or model fingerprint is a
    clear error, never a silently wrong prediction.
    """
    enc_cfg = run.config.get("encoder")
    if enc_cfg is None:
        return None
    if encoder is None:
        from ladybot.language.encoders import make_encoder

        encoder = make_encoder(enc_cfg["name"], encoder_path or run.config["train"]["language"].get("encoder_path"))
    if encoder.dim != run.spec.embed_dim:
        raise LadybotError(f"{run.path}: trained with {enc_cfg['dim']}-D {enc_cfg['name']} embeddings, "
                           f"the encoder here gives {encoder.dim}-D")
    if encoder.key != enc_cfg["key"]:
        raise LadybotError(f"{run.path}: trained with encoder {enc_cfg['key']}, found {encoder.key}")
    return encoder


@dataclass
class LoadedRun:
    """A trained run with its encoder and window spec, ready to predict."""

    run: Run
    spec: WindowSpec
    encoder: object | None
    classes: tuple[str, ...]
    task: str
    grounder: object | None = None  # the grounded variant's text-side grounder (ladybot.language.decisions)

    @property
    def path(self) -> Path:
        return self.run.path

    @property
    def config(self) -> dict:
        return self.run.config

    @property
    def model(self) -> torch.nn.Module:
        return self.run.model

    @property
    def device(self) -> torch.device:
        return self.run.device

    def embed(self, texts: list[str]) -> list[np.ndarray | None]:
        """One embedding per text (``None`` each for a run without language)."""
        if self.encoder is None:
            return [None] * len(texts)
        return list(self.encoder.encode(texts))

    def predict(self, windows: Windows, embedding: np.ndarray | None) -> Prediction:
        """The network on a batch of windows under one instruction embedding."""
        return predict(self.run.model, windows, embedding, self.run.device)

    def predict_one(self, observed: np.ndarray, lookahead_s: float, instruction: str) -> dict:
        """Scores, chosen slot and its predicted absolute position for one table-top window, or
        the refusal (``refused``, ``reason``; grounded runs) of words that name no known box.

        ``observed: (N, W+1, 3)`` observed absolute positions of frames ``k-W..k`` (metres).
        """
        from ladybot.windows.tabletop import observed_to_input

        if not instruction or not instruction.strip():
            raise LadybotError("empty instruction")
        observed = np.asarray(observed, dtype=np.float64)
        x = observed_to_input(observed)
        n, w, _ = x.shape
        mspec = self.run.spec
        if n * w * 3 != mspec.pose_features:
            n_boxes = mspec.pose_features // 3 // mspec.window
            raise LadybotError(f"window {observed.shape} does not fit the run "
                               f"(it takes {n_boxes} boxes x {mspec.window + 1} frames)")
        hi = self.spec.max_lookahead_s
        if not 0 < lookahead_s <= hi + 1e-9:
            raise LadybotError(f"look-ahead must be in (0, {hi:.3f}] s (the trained range), got {lookahead_s}")
        win = Windows(
            x=x[None], lookahead_s=np.array([lookahead_s], np.float32), valid=np.ones((1, 1), bool),
            label=np.zeros((1, 1), np.int64), target=np.zeros((1, 1, 3), np.float32),
            future=np.zeros((1, 1, 3)), anchor=observed[None, :, -1], episode=np.zeros(1, np.int64),
            frame=np.zeros(1, np.int64), lookahead=np.zeros(1, np.int64),
        )
        d = decide(self, [instruction])[0]
        if d.asked:  # the calibrated set holds two or three boxes: a question, no prediction
            return {"instruction": instruction, "refused": False, "asked": True, "question": d.reason,
                    "candidates": list(d.candidates), "choice": None, "lookahead_s": float(lookahead_s)}
        if d.refused:
            return {"instruction": instruction, "refused": True, "reason": d.reason, "choice": None,
                    "lookahead_s": float(lookahead_s)}
        p = self.predict(win, d.embedding)
        choice = int(p.choice[0])
        return {
            "instruction": instruction,
            "refused": False,
            **({"grounded_as": d.grounded_as} if d.grounded_as else {}),
            "scores": p.probs[0].tolist(),
            "choice": choice,
            "position": (observed[choice, -1] + p.offset[0]).tolist(),
            "lookahead_s": float(lookahead_s),
        }


def open_run(
    run_dir: str | Path, task: str | None = None, device: str = "auto", encoder_path: str | None = None,
    encoder=None, fold_record: dict | None = None,
) -> LoadedRun:
    """Load a run and the encoder it was trained with; ``task`` / ``fold_record`` are checked."""
    run = load_run(run_dir, device)
    tcfg = run.config.get("task", {})
    if task is not None and tcfg.get("name") != task:
        raise LadybotError(f"{run_dir}: not a {task} run (task {tcfg.get('name')!r})")
    for k, v in (fold_record or {}).items():
        if tcfg.get(k) != v:
            raise LadybotError(f"{run_dir}: not the run of this fold ({k} {tcfg.get(k)!r}, expected {v!r})")
    try:
        spec = WindowSpec(**tcfg["window"])
    except (KeyError, TypeError) as e:
        raise LadybotError(f"{run_dir}: config has no valid window spec ({e})") from None
    enc = run_encoder(run, encoder_path, encoder)
    return LoadedRun(run, spec, enc, tuple(run.config["classes"]), tcfg.get("name", ""),
                     run_grounder(run.path, run.config, enc))
