"""What an instruction means to a trained run: its embedding for the network, or a refusal.

:func:`decide` is the one place every consumer (eval, predict, the closed loop) asks what an
instruction means. For the paper's variants it only embeds the text and never refuses. A run
of the ``grounded`` variant carries a text-side grounder (:mod:`ladybot.language.grounding`,
saved as ``grounder.json`` in the run folder): a grounded instruction reaches the network as
its class's canonical embedding, a refused one never reaches it. A hand run with words carries
an action refuser (:mod:`ladybot.language.action_refusal`).

The run is duck-typed (a :class:`ladybot.predictors.network.LoadedRun`): this module sits below
the predictors that load runs and the tasks that train them.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ladybot.errors import LadybotError
from ladybot.language import typos
from ladybot.language.grounding import (
    Grounder,
    Sentence,
    calibrate_threshold,
    fit_grounder,
    grounding_metrics,
    load_grounder,
    load_sentences,
    rule_settings,
)

VARIANT = "grounded"
"""The training variant whose runs carry a grounder."""
GROUNDER_FILE = "grounder.json"
GROUNDING_METHOD = "span"
GROUNDING_L2 = 1e-5
GROUNDING_TYPOS = True
GROUNDING_SCORE = "margin"
"""Method (``span``: a refused sentence is re-read part by part, its clauses and its motion
phrases, see :func:`ladybot.language.grounding.motion_phrases`; chosen against ``phrase``), L2
weight, typo tolerance and open-set score (the margin of the decided label's probability over
the next one, chosen against the plain probability and the max-logit), each chosen on the
validation sentences (``benchmarks/bench_grounding.py``); the encoder is
``LanguageConfig.grounding_encoder``."""


def fit_run_grounder(encoder, sentences: Sequence[Sentence] | None = None) -> Grounder:
    """Fit on the training sentences, choose the threshold on the validation sentences."""
    sents = load_sentences() if sentences is None else list(sentences)
    train = [s for s in sents if s.set == "train"]
    val = [s for s in sents if s.set == "val"]
    g = fit_grounder(train, encoder.encode, GROUNDING_METHOD, GROUNDING_L2, typos=GROUNDING_TYPOS,
                     score=GROUNDING_SCORE)
    g.threshold = calibrate_threshold(g, val, encoder.encode)
    g.info = {"encoder": encoder.key, "encoder_name": encoder.name, "train_sentences": len(train),
              "real_word_zipf": typos.REAL_WORD_ZIPF if GROUNDING_TYPOS else None, "rules": rule_settings(),
              "val_sentences": len(val), "val": grounding_metrics(g.ground([s.text for s in val], encoder.encode), val)}
    g.encoder = encoder
    return g


def grounding_encoder(name: str, encoder):
    """The grounder's encoder: the network's ``encoder`` when it is the one named, else a new
    cached one (the grounder embeds text; the network only sees canonical embeddings)."""
    from ladybot.language.encoders import make_encoder

    return encoder if encoder is not None and encoder.name == name else make_encoder(name)


def run_grounder(run_dir: str | Path, config: dict, encoder=None):
    """The saved grounder of a grounded run; the action refuser of a hand run with words
    (:mod:`ladybot.language.action_refusal`); None for the table-top paper variants."""
    variant = config.get("train", {}).get("language", {}).get("variant")
    if config.get("task", {}).get("name") == "hands" and encoder is not None and variant != "no-language":
        from ladybot.language.action_refusal import fit_action_refuser

        return fit_action_refuser(encoder)
    if variant != VARIANT:
        return None
    g = load_grounder(Path(run_dir) / GROUNDER_FILE)
    if not g.info.get("encoder_name"):
        raise LadybotError(f"{run_dir}: its {GROUNDER_FILE} does not name its encoder; retrain the run (ladybot train)")
    g.encoder = grounding_encoder(g.info["encoder_name"], encoder)
    if g.info.get("encoder") and g.encoder.key != g.info["encoder"]:
        raise LadybotError(f"{run_dir}: its grounder was fitted with encoder {g.info['encoder']}, "
                           f"but {g.encoder.key} is installed; retrain the run (ladybot train)")
    return g


@dataclass(frozen=True)
class Decision:
    """What one instruction means to a run: the embedding fed to the network, or a refusal.

    grounded_as: the class the grounder read (None for the paper's variants or when refused).
    """

    text: str
    embedding: np.ndarray | None
    refused: bool
    reason: str
    grounded_as: str | None = None
    confidence: float | None = None


def decide(lr, texts: Sequence[str]) -> list[Decision]:
    """Ground and embed ``texts`` once for the loaded run ``lr`` (a ``LoadedRun``)."""
    texts = [" ".join(t.split()) for t in texts]
    if any(not t for t in texts):
        raise LadybotError("empty instruction")
    grounder = getattr(lr, "grounder", None)
    if grounder is None:
        return [Decision(t, e, False, "") for t, e in zip(texts, lr.embed(list(texts)))]
    if getattr(grounder, "refuse_only", False):  # hands: the words' own embedding, or a refusal
        gs = grounder.ground(texts, lr.encoder.encode)
        return [Decision(t, None if g.refused else e, g.refused, g.reason, None, g.confidence)
                for t, e, g in zip(texts, lr.embed(list(texts)), gs)]
    canon = lr.run.config["canonical"]
    protos = dict(zip(lr.classes, lr.embed([canon[c] for c in lr.classes])))
    out = []
    for g in grounder.ground(texts, (getattr(grounder, "encoder", None) or lr.encoder).encode):
        if g.refused:
            out.append(Decision(g.text, None, True, g.reason, None, g.confidence))
        else:
            out.append(Decision(g.text, protos[g.cls], False, g.reason, g.cls, g.confidence))
    return out
