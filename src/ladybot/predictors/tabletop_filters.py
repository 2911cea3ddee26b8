"""The filters of :mod:`ladybot.predictors.filters` on the table-top task.

- :func:`fit_on_training`: the filter parameters, fitted on windows of the TRAINING split (at
  the noise level they will be used at), never on test windows;
- :func:`ground_class`: the class an instruction is grounded to (the nearest class centroid
  of the training bag's embeddings, cosine), which primes the language IMM in the grasp loop;
- :class:`FilterPredictor`: a filter in the closed grasp loop (selection: the run's LaDyNet
  scores; position: the filter on the box LaDyNet picks; the language IMM's prior: the
  grounded class of the instruction).
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import asdict
from pathlib import Path

import numpy as np

from ladybot.data.episodes import TARGET_CLASSES, load_split, read_meta
from ladybot.language.instructions import InstructionBags
from ladybot.predictors.base import register_predictor
from ladybot.predictors.filters import (
    FILTERS,
    IMM,
    FilterParams,
    filter_modes,
    fit_filter_params,
    language_prior,
)
from ladybot.windows.base import WindowSpec
from ladybot.windows.tabletop import tabletop_windows

FIT_SEED = 20_251_101  # training windows the filter parameters are fitted on
FIT_WINDOWS_PER_CLASS = 600
FIT_VERSION = 1  # bump when the fit procedure changes: invalidates the on-disk cache
_FITS: dict[str, tuple[FilterParams, dict]] = {}


def fit_on_training(
    data_dir: str | Path, wcfg: WindowSpec, noise_sigma: float, per_class: int = FIT_WINDOWS_PER_CLASS,
) -> tuple[FilterParams, dict]:
    """Filter parameters fitted on ``per_class`` training windows per class.

    The windows are drawn like training windows (``FIT_SEED``) with noise ``noise_sigma`` (m).
    Returns the parameters and the fit record (grids and training errors). The fit is
    deterministic, so it is cached in the process and on disk (``$LADYBOT_CACHE/filters/``),
    keyed by the training split's content hash, the window geometry, the noise and the
    procedure's version.
    """
    from ladybot.io import write_json
    from ladybot.language.encoders import default_cache_dir

    meta = read_meta(data_dir)
    key_text = json.dumps([FIT_VERSION, meta["hash"], asdict(wcfg), float(noise_sigma), per_class, FIT_SEED])
    key = hashlib.sha256(key_text.encode()).hexdigest()[:20]
    path = default_cache_dir() / "filters" / f"{key}.json"
    if key not in _FITS and path.is_file():
        try:
            cached = json.loads(path.read_text())
            _FITS[key] = (FilterParams(**cached["params"]), cached["fit"])
        except (json.JSONDecodeError, KeyError, TypeError):
            pass  # a damaged entry is refitted and rewritten
    if key not in _FITS:
        eps = load_split(data_dir, "train")
        rng = np.random.default_rng(FIT_SEED)
        w = tabletop_windows(eps.positions, eps.classes, rng, wcfg, noise_sigma=noise_sigma,
                             n_classes=len(TARGET_CLASSES), keep_observed=True)
        obs, look, fut, cls = [], [], [], []
        for ci, c in enumerate(TARGET_CLASSES):
            idx = np.flatnonzero(w.valid[:, ci])
            idx = rng.choice(idx, size=min(per_class, idx.size), replace=False)
            obs.append(w.observed[idx, w.label[idx, ci]])
            look.append(w.lookahead[idx])
            fut.append(w.future[idx, ci])
            cls += [c] * idx.size
        circ = eps.classes == TARGET_CLASSES.index("circular")
        omega_abs = np.abs(np.broadcast_to(eps.omega[:, None], eps.classes.shape)[circ])
        params, record = fit_filter_params(np.concatenate(obs), np.concatenate(look), np.concatenate(fut),
                                           np.array(cls, dtype=object), wcfg.fps, omega_abs)
        record.update(seed=FIT_SEED, noise_sigma_m=float(noise_sigma), split="train", version=FIT_VERSION)
        _FITS[key] = (params, record)
        write_json(path, {"params": params.to_dict(), "fit": record})
    return _FITS[key]


def ground_class(encoder, text: str, bags: InstructionBags) -> str:
    """The class whose training-bag embedding centroid is nearest (cosine) to ``text``'s."""
    v = np.asarray(encoder.encode([text]), np.float64)[0]
    best, best_sim = bags.classes[0], -np.inf
    for c in bags.classes:
        e = np.asarray(encoder.encode(list(bags.train[c])), np.float64)
        centroid = e.mean(axis=0)
        sim = float(v @ centroid / (np.linalg.norm(v) * np.linalg.norm(centroid) + 1e-12))
        if sim > best_sim:
            best, best_sim = c, sim
    return best


class FilterPredictor:
    """The grasp loop's predictor: LaDyNet picks the box, a filter predicts where it will be.

    ``ladynet``: a :class:`~ladybot.experiments.grasp.LaDyNetPredictor` (its scores are the
    selection, its look-ahead clamp is used); ``name``: one of
    :data:`~ladybot.predictors.filters.FILTERS`; ``grounded``: the instruction's grounded class
    (primes ``imm_language``). The filter tracks every box recursively, as a filter does in a
    loop: the first window initialises it (the batch filter over its 51 frames); each later
    window that is the previous one moved on by one frame costs one step; a repeated window
    costs nothing; any other window re-initialises. So in the loop it has seen every frame since
    the first window, more than the 51 frames of the windowed evaluation.
    """

    def __init__(self, ladynet, name: str, params: FilterParams, grounded: str | None = None) -> None:
        if name not in FILTERS:
            raise ValueError(f"unknown filter {name!r} (choose from {', '.join(FILTERS)})")
        if name == "imm_language" and grounded is None:
            raise ValueError("imm_language needs the grounded instruction class")
        self.ladynet, self.name, self.params, self.grounded = ladynet, name, params, grounded
        self.fps = params.fps
        self.state: IMM | None = None
        self.last: np.ndarray | None = None  # (N, 3) newest measurement fed to the state
        self.steps = 0  # recursive steps taken (for tests and benchmarks)

    @property
    def refused(self) -> bool:
        """LaDyNet's grounding refused the instruction (the loop then does not run the episode)."""
        return bool(getattr(self.ladynet, "refused", False))

    @property
    def asked(self) -> bool:
        """LaDyNet's grounding asked which box was meant (the loop then does not run the episode)."""
        return bool(getattr(self.ladynet, "asked", False))

    @property
    def refusal_reason(self) -> str:
        return str(getattr(self.ladynet, "refusal_reason", ""))

    def reset(self) -> None:
        """Forget the tracks (a new episode starts from its first window)."""
        self.state, self.last = None, None
        if hasattr(self.ladynet, "reset"):
            self.ladynet.reset()

    def _track(self, obs: np.ndarray) -> None:
        if self.state is not None and self.last is not None and self.last.shape == obs[:, -1].shape:
            if np.array_equal(obs[:, -1], self.last):
                return
            if np.array_equal(obs[:, -2], self.last):
                self.state.step(obs[:, -1, :2])
                self.last = obs[:, -1].copy()
                self.steps += 1
                return
        prior = language_prior(self.grounded, self.params.eps) if self.name == "imm_language" else None
        self.state = IMM(self.params, filter_modes(self.name), obs[:, 0, :2], prior)
        for t in range(1, obs.shape[1]):
            self.state.step(obs[:, t, :2])
        self.last = obs[:, -1].copy()

    def predict(self, observed: np.ndarray, lookahead_s: float) -> tuple[np.ndarray, np.ndarray]:
        """``observed: (N, W+1, 3)`` m, ``lookahead_s`` s -> LaDyNet scores ``(N,)``, the filter's
        position ``(3,)`` of the top-scoring box at ``k + lookahead`` (clamped like LaDyNet's)."""
        scores, _ = self.ladynet.predict(observed, lookahead_s)
        choice = int(np.argmax(scores))
        obs = np.asarray(observed, float)
        self._track(obs)
        look = float(np.clip(lookahead_s, self.ladynet.min_s, self.ladynet.max_s))
        xy = self.state.extrapolate(np.full(obs.shape[0], look * self.fps))[choice]
        return scores, np.r_[xy, obs[choice, :, 2].mean()]


def _factory(name: str):
    def make(loaded_run, instruction, *, data: str | Path, noise_sigma: float = 0.0) -> FilterPredictor:
        """LaDyNet selects; filter ``name`` fitted on ``data``'s training split at ``noise_sigma``."""
        from ladybot.language.instructions import Instruction, load_bags
        from ladybot.predictors.ladynet import LaDyNetPredictor

        text = instruction.text if isinstance(instruction, Instruction) else instruction
        params, _ = fit_on_training(data, loaded_run.spec, noise_sigma)
        encoder = loaded_run.encoder
        if encoder is None:
            from ladybot.language.encoders import make_encoder

            encoder = make_encoder("minilm")
        grounded = ground_class(encoder, text, load_bags("tabletop"))
        return FilterPredictor(LaDyNetPredictor(loaded_run, instruction), name, params, grounded)

    return make


for _name in FILTERS:
    register_predictor(_name, _factory(_name))
