"""Grounding: the sentence protocol (three disjoint sets), the negation rule, refusal everywhere."""

from __future__ import annotations

import json
from collections import Counter
from pathlib import Path

import numpy as np
import pytest
import torch

from ladybot.data.episodes import TabletopDataConfig, generate_episodes
from ladybot.errors import LadybotError
from ladybot.evaluation.metrics import score_decision
from ladybot.language.decisions import decide
from ladybot.language.grounding import (
    BOX_CLASSES,
    CLASSES,
    LABELS,
    Grounder,
    Sentence,
    calibrate_threshold,
    clauses_of,
    fit_grounder,
    grounding_metrics,
    load_grounder,
    load_sentences,
    motion_phrases,
    normalise,
    restore_apostrophes,
    save_grounder,
    scope_alternatives,
    split_negation,
)
from ladybot.language.instructions import load_bags, read_instruction_file
from ladybot.model.ladynet import ModelSpec, build_model
from ladybot.predictors.network import LoadedRun
from ladybot.tasks import get_task
from ladybot.tasks.grounded import grounded_bags
from ladybot.training.config import resolve_config
from ladybot.training.loop import train
from ladybot.training.runs import Run
from ladybot.windows.base import TABLETOP_WINDOW
from ladybot.windows.tabletop import tabletop_windows

torch.set_num_threads(1)


# ------------------------------------------------------------------------------------- protocol
def test_the_three_sets_are_disjoint_and_the_paper_ni_sentences_are_test_only():
    sents = load_sentences()
    where: dict[str, set[str]] = {}
    for s in sents:
        where.setdefault(normalise(s.text), set()).add(s.set)
    clashes = {t: v for t, v in where.items() if len(v) > 1}
    assert not clashes
    paper = load_bags("tabletop")
    ni = {normalise(t) for c in paper.classes for t in paper.test[c]}
    assert not ni & {k for k, v in where.items() if v & {"train", "val"}}
    assert len(ni) == 8


def _second_test_set_texts() -> set[str]:
    """The rows of the second test set, retired into val, read from under their comment."""
    from importlib import resources

    raw = resources.files("ladybot").joinpath("language/grounding.tsv").read_text("utf-8").splitlines()
    start = next(i for i, line in enumerate(raw) if line.startswith("# retired test set 2:"))
    out = set()
    for line in raw[start + 1:]:
        if line.startswith("# retired test set 3:"):
            break
        if line.strip() and not line.startswith("#"):
            out.add(" ".join(line.split("\t")[3].split()))
    assert len(out) >= 120
    return out


def test_the_vocabulary_review_keeps_words_held_out_when_written_and_ni_trigrams_out_of_training():
    """grounding_vocab.tsv (ladybot.language.training_rows.vocab) is training-only and honours its guards."""
    base = load_sentences(with_vocab=False)
    vocab = [s for s in load_sentences(with_paper_bag=False) if s not in set(base)]
    assert len(vocab) > 500 and {s.set for s in vocab} == {"train"}

    def words(t):
        return normalise(t).split()

    def trigrams(t):
        w = words(t)
        return {tuple(w[i:i + 3]) for i in range(len(w) - 2)}

    paper = load_bags("tabletop")
    ni = set().union(*(trigrams(t) for c in paper.classes for t in paper.test[c]))
    # the guard was written while the second test set was the test set (it is now retired into val,
    # under its own comment); its words that no earlier sentence has stay out of the vocabulary rows
    second_set = _second_test_set_texts()
    seen = set().union(*(set(words(s.text)) for s in base if s.set != "test" and s.text not in second_set))
    test_only = set().union(*(set(words(t)) for t in second_set)) - seen
    assert "inert" in test_only and "straightforward" not in test_only
    assert not [s.text for s in vocab if trigrams(s.text) & ni or set(words(s.text)) & test_only]
    assert any("straightforward" in words(s.text) for s in vocab)  # the NI 4 review, as the README says


def test_each_held_out_set_has_30_sentences_per_class_with_negations():
    sents = load_sentences()
    for split in ("val", "test"):
        per = Counter(s.cls for s in sents if s.set == split)
        assert all(per[c] >= 30 for c in CLASSES), (split, per)
        neg = Counter(s.cls for s in sents if s.set == split and s.kind == "negation")
        assert neg["linear"] >= 10 and neg["circular"] >= 10, (split, neg)
    assert sum(s.set == "train" and s.cls == "rest" for s in sents) >= 30


def test_instruction_files_accept_every_class(tmp_path):
    f = tmp_path / "i.tsv"
    f.write_text("linear\tgo straight\ncircular\tgo round\nrest\tthe still one\nnone\tmake tea\n")
    assert [i.cls for i in read_instruction_file(f, CLASSES)] == list(CLASSES)
    f.write_text("upward\tflying\n")
    with pytest.raises(LadybotError, match="unknown class"):
        read_instruction_file(f, CLASSES)


def test_grounding_file_errors_name_the_line(tmp_path):
    f = tmp_path / "g.tsv"
    f.write_text("train\tlinear\tplain\tgo straight\nval\tsideways\tplain\tmove sideways\n")
    with pytest.raises(LadybotError, match=":2:"):
        load_sentences(f)


def test_normalise_ignores_case_space_and_punctuation():
    assert normalise("  The  STILL box, please! ") == normalise("the still box please")


# ------------------------------------------------------------------------------------- negation rule
def test_split_negation_finds_the_cue_and_its_scope():
    assert split_negation("Take the moving box that does not go in a straight line") == (
        "Take the moving box that does", "go in a straight line")
    assert split_negation("the one that isn't circling") == ("the one that is", "circling")
    assert split_negation("grab the box going straight") is None
    assert split_negation("Not the circling one") == ("", "the circling one")


def test_negation_cues_without_apostrophes_and_scopes_naming_two_motions():
    assert restore_apostrophes("Grab the box that doesnt move, it isnt, Wont, cant") == (
        "Grab the box that doesn't move, it isn't, Won't, can't")
    assert restore_apostrophes("I want the pint of paint") == "I want the pint of paint"  # no auxiliary
    assert scope_alternatives("moving in a line or in a circle") == ["moving in a line", "in a circle"]
    assert scope_alternatives("sliding straight nor spinning") == ["sliding straight", "spinning"]
    assert scope_alternatives("rotating and not sliding") == ["rotating", "sliding"]
    assert scope_alternatives("circling and going straight") is None  # "and" without a cue negates one
    assert scope_alternatives("spinning") is None
    assert split_negation("the box that is neither straight nor round") == ("the box that is", "straight nor round")


def test_v11_readings_non_aint_and_a_scope_that_ends_at_the_clause():
    from ladybot.language.grounding import NEGATION

    assert split_negation("The moving box, not the straight one, grab it") == ("The moving box", "the straight one")
    assert split_negation("Grab the non-moving box") == ("Grab the", "moving box")
    assert NEGATION.search("the box going round non-stop") is None and NEGATION.search("a nonsense") is None
    assert restore_apostrophes("the one that aint moving") == "the one that ain't moving"
    assert split_negation(restore_apostrophes("the one that aint moving")) == ("the one that ai", "moving")


def test_v12_rules_refuse_motions_no_box_makes_and_read_a_negated_stop_as_keeps(monkeypatch):
    from ladybot.language import grounding

    g = fit_grounder(TRAIN, _keyword_embed, "span", 1e-4)
    texts = ["the box zigzagging round in a circle", "the box going round in a circle",
             "the moving box that is not wobbling round", "the box that never stops going round",
             "the box that doesnt stop moving", "before it falls off, the box going round"]
    got = g.ground(texts, _keyword_embed)
    assert [r.cls for r in got] == [None, "circular", "linear", "circular", None, "circular"]
    assert got[0].reason == "it names a motion no box makes ('zigzagging')"
    assert got[4].reason.startswith("ambiguous: it fits both moving boxes")  # "keeps moving"
    assert got[3].reason.endswith("('never stops' read as 'keeps')") and got[3].text == texts[3]
    assert restore_apostrophes("the one that won't stop, it never ceases") == "the one that keeps, it keeps"
    monkeypatch.setattr(grounding, "UNKNOWN_MOTION", None)  # without the rule: the embedding alone decides
    assert g.ground(texts[:1], _keyword_embed)[0].cls == "circular"
    monkeypatch.setattr(grounding, "DOUBLE_NEGATION", False)  # "never" negates "stops going round"
    assert g.ground(texts[3:4], _keyword_embed)[0].refused


def test_one_negated_motion_names_the_other_box_only_among_the_moving_ones(monkeypatch):
    """'the box that is not going round' fits the linear box and the box at rest: refused."""
    from ladybot.language import grounding

    g = fit_grounder(TRAIN, _keyword_embed, "negation-rule", 1e-4)
    texts = ["the box that is not going round", "the moving box that is not going round", "the box that is not moving"]
    got = g.ground(texts, _keyword_embed)
    assert [r.cls for r in got] == [None, "linear", "rest"]
    assert got[0].reason.startswith("ambiguous: not circular fits the linear box and the box at rest")
    monkeypatch.setattr(grounding, "MOVING_HEAD", None)  # without the guard: any words before the cue
    assert g.ground(texts[:1], _keyword_embed)[0].cls == "linear"


def test_both_motions_negated_name_the_box_at_rest_and_apostrophes_are_optional():
    g = fit_grounder(TRAIN, _keyword_embed, "negation-rule", 1e-4)
    texts = ["the moving one that doesnt go straight", "the box that is not going straight or round",
             "the box that is neither in a line nor in a circle", "the box that is not round and not straight",
             "the box that is not moving or going round", "the moving box that is not going round and straight"]
    got = [r.cls for r in g.ground(texts, _keyword_embed)]
    assert got == ["circular", "rest", "rest", "rest", "rest", "linear"]
    assert g.ground(texts[:1], _keyword_embed)[0].text == texts[0]  # the user's words are kept
    assert "both motions" in g.ground(texts[1:2], _keyword_embed)[0].reason


def test_a_sentence_refused_as_a_whole_is_read_clause_by_clause():
    assert clauses_of("The box on the straight track, grab it") == ["The box on the straight track", "grab it"]
    assert clauses_of("grab the box going straight") == []
    g = fit_grounder(TRAIN, _keyword_embed, "phrase", 1e-4)
    g.threshold = 0.9  # the whole sentence is unsure; its motion clause alone is not
    (r,) = g.ground(["make me a cup of tea, the box in a circle"], _keyword_embed)
    assert r.cls == "circular" and r.reason.startswith("clause ")
    assert g.ground(["make me a cup of tea the box in a circle"], _keyword_embed)[0].refused  # one clause: unsure
    assert g.ground(["make me a cup of tea, what is the time"], _keyword_embed)[0].refused  # no clause names a box
    two = g.ground(["make me a cup of tea, the box in a straight line, the box in a circle"], _keyword_embed)[0]
    assert two.refused  # two clauses naming two boxes stay refused


def test_span_reads_the_motion_phrase_after_an_object_noun_in_each_clause():
    assert "whirling around" in motion_phrases("Go grab the box whirling around")
    assert "gliding along the belt" in motion_phrases("There, the carton gliding along the belt, take it")
    assert motion_phrases("Take the box that whirls") == ["whirls"]  # after the relative marker only
    text = "make me a cup of tea and hand me the box going round"
    phrase, span = (fit_grounder(TRAIN, _keyword_embed, m, 1e-4) for m in ("phrase", "span"))
    phrase.threshold = span.threshold = 0.9  # the whole sentence is unsure; its motion phrase alone is not
    assert phrase.ground([text], _keyword_embed)[0].refused  # no relative marker: phrase cannot find it
    (r,) = span.ground([text], _keyword_embed)
    assert r.cls == "circular" and r.reason.startswith("words 'going round'")
    two = span.ground(["make me a cup of tea, the box in a straight line, the block going round"], _keyword_embed)[0]
    assert two.refused  # parts naming two boxes stay refused


def test_the_frame_review_is_reproducible_training_rows_of_the_boxes():
    """grounding_frames.tsv is what ladybot.language.training_rows.frames writes: training rows
    of the three boxes in other frames, and none rows of frames without a motion, none copying a
    held-out sentence."""
    from ladybot.language.training_rows import frames as grounding_frames

    base = load_sentences(with_frames=False)
    frames = [s for s in load_sentences(with_paper_bag=False) if s not in set(base)]
    assert {s.set for s in frames} == {"train"}
    assert Counter(s.cls for s in frames) == {**{c: grounding_frames.PER_LABEL for c in BOX_CLASSES},
                                              "none": grounding_frames.NONE_ROWS}
    assert {s.kind for s in frames if s.cls == "none"} == {"ambiguous", "phrase", "unrelated"}
    assert [(s.cls, s.kind, s.text) for s in frames] == grounding_frames.generate()
    held = {normalise(s.text) for s in base if s.set != "train"}
    assert not [s for s in frames if normalise(s.text) in held]


def test_near_miss_rows_come_after_the_shipped_frames_and_copy_no_held_out_sentence():
    """The frame review's generate(near_miss_rows=N), compared on val and not shipped, adds N
    none rows naming a motion none of the boxes makes, leaving the shipped rows as they are."""
    from ladybot.language.training_rows import frames as grounding_frames

    shipped = grounding_frames.generate()
    more = grounding_frames.generate(near_miss_rows=40)
    assert more[: len(shipped)] == shipped and len(more) == len(shipped) + 40
    extra = more[len(shipped):]
    assert {(c, k) for c, k, _ in extra} == {("none", "unknown")}
    assert all(any(m in normalise(t) for m in grounding_frames.NEAR_MISS) for _, _, t in extra)
    taken = {normalise(s.text) for s in load_sentences()}
    assert not [t for _, _, t in extra if normalise(t) in taken]


WORDS = {"straight": 0, "line": 0, "circle": 1, "round": 1, "still": 2, "rest": 2, "moving": 3, "moves": 3}


def _keyword_embed(texts: list[str]) -> np.ndarray:
    """A transparent stand-in encoder: one dimension per motion word group, one for other words."""
    out = np.zeros((len(texts), 5))
    for i, t in enumerate(texts):
        for w in normalise(t).split():
            out[i, WORDS.get(w, 4)] += 1.0 if w in WORDS else 0.1
    return out / np.maximum(np.linalg.norm(out, axis=1, keepdims=True), 1e-12)


TRAIN = [Sentence("train", c, k, t) for c, k, t in [
    ("linear", "plain", "go in a straight line"), ("linear", "phrase", "straight"), ("linear", "phrase", "line"),
    ("circular", "plain", "go round in a circle"), ("circular", "phrase", "circle"), ("circular", "phrase", "round"),
    ("rest", "plain", "the box at rest"), ("rest", "phrase", "still"), ("none", "moving", "moving"),
    ("none", "moving", "the box that moves"), ("none", "unrelated", "make me a cup of tea"),
    ("none", "unrelated", "what is the time"),
]]


def test_negation_among_the_moving_boxes_names_the_other_one():
    g = fit_grounder(TRAIN, _keyword_embed, "negation-rule", 1e-4)
    texts = ["the moving box that is not going round", "the moving one that does not go straight",
             "the box that is not moving", "pick the box going round", "the box that is not at rest",
             "make me a cup of tea"]
    got = [r.cls for r in g.ground(texts, _keyword_embed)]
    assert got == ["linear", "circular", "rest", "circular", None, None]
    r = g.ground(["the box that is not at rest"], _keyword_embed)[0]
    assert r.refused and "ambiguous" in r.reason


def test_sides_around_or_naming_different_boxes_are_refused_as_ambiguous(monkeypatch):
    from ladybot.language import grounding

    g = fit_grounder(TRAIN, _keyword_embed, "span", 1e-4)
    texts = ["the box going in a straight line or round in a circle", "the box going round or the box that moves",
             "the box going round in a circle or round", "the box at rest"]
    got = g.ground(texts, _keyword_embed)
    assert [r.cls for r in got] == [None, None, "circular", "rest"]
    assert got[0].reason == "ambiguous: its sides around 'or' name circular and linear"
    assert got[1].reason == "ambiguous: its sides around 'or' name circular and moving"
    monkeypatch.setattr(grounding, "DISJUNCTION", False)  # without the rule: the whole sentence decides
    assert g.ground(texts[:1], _keyword_embed)[0].cls is not None


def test_a_plain_classifier_does_not_read_negation():
    """Without the rule the words of the negated motion win: the reason the rule exists."""
    g = fit_grounder(TRAIN, _keyword_embed, "classifier", 1e-4)
    assert g.ground(["the moving box that is not going round in a circle"], _keyword_embed)[0].cls == "circular"


def test_threshold_refuses_unsure_decisions_and_round_trips(tmp_path):
    g = fit_grounder(TRAIN, _keyword_embed, "negation-rule", 1e-4)
    g.threshold = 1.01
    r = g.ground(["go in a straight line"], _keyword_embed)[0]
    assert r.refused and "below the validated threshold" in r.reason
    save_grounder(tmp_path / "g.json", g)
    h = load_grounder(tmp_path / "g.json")
    assert h.threshold == g.threshold and np.array_equal(h.weight, g.weight)
    (tmp_path / "bad.json").write_text("{")
    with pytest.raises(LadybotError, match="unreadable grounder"):
        load_grounder(tmp_path / "bad.json")


def test_open_set_scores_are_the_probability_its_margin_or_the_logit(tmp_path):
    text = ["go in a straight line"]
    z = fit_grounder(TRAIN, _keyword_embed, "negation-rule", 1e-4).logits(_keyword_embed(text))[0]
    p = np.exp(z - z.max()) / np.exp(z - z.max()).sum()
    i = int(np.argmax(p))
    want = {"confidence": p[i], "margin": p[i] - np.sort(p)[-2], "maxlogit": z[i]}
    for score, value in want.items():
        g = fit_grounder(TRAIN, _keyword_embed, "negation-rule", 1e-4, score=score)
        (d,) = g.ground(text, _keyword_embed)
        assert d.cls == "linear" and d.confidence == pytest.approx(value)
        save_grounder(tmp_path / "g.json", g)
        assert load_grounder(tmp_path / "g.json").score == score
    assert 0 < want["margin"] < want["confidence"]
    with pytest.raises(LadybotError, match="open-set score"):
        fit_grounder(TRAIN, _keyword_embed, "negation-rule", 1e-4, score="energy")


def test_the_shape_rows_are_training_none_rows_that_copy_no_held_out_wording():
    """A shape, size or colour is not a motion; the rows share no word trigram with val or test."""
    from importlib import resources

    raw = resources.files("ladybot").joinpath("language/grounding.tsv").read_text("utf-8").splitlines()
    start = next(i for i, line in enumerate(raw) if line.startswith("# shapes, sizes and colours"))
    block = []
    for line in raw[start + 1:]:
        if line.startswith("#") and block:
            break
        if line.strip() and not line.startswith("#"):
            block.append(line.split("\t"))
    assert len(block) >= 40 and all(r[:3] == ["train", "none", "unknown"] for r in block)
    assert any("round" in r[3].split() for r in block)

    def trigrams(t):
        w = normalise(t).split()
        return {tuple(w[i:i + 3]) for i in range(len(w) - 2)}

    # the held-out sentences that existed when the rows were drawn (up to retired test set 4); later sets were
    # written after them and may share a frame ("bring me the")
    end = next(i for i, line in enumerate(raw) if line.startswith("# val probes of retired test set 4's errors"))
    held = set().union(*(trigrams(line.split("\t")[3]) for line in raw[:end]
                         if line.startswith(("val\t", "test\t"))))
    assert len(held) > 1000 and not [r[3] for r in block if trigrams(r[3]) & held]


def test_calibration_keeps_valid_refusals_within_the_budget():
    g = fit_grounder(TRAIN, _keyword_embed, "negation-rule", 1e-4)
    val = [Sentence("val", c, "plain", t) for c, t in [
        ("linear", "straight line please"), ("circular", "a circle"), ("rest", "still box"),
        ("none", "call my mother"), ("none", "what is the weather")]]
    t = calibrate_threshold(g, val, _keyword_embed, max_valid_refused=0.0)
    g.threshold = t
    m = grounding_metrics(g.ground([s.text for s in val], _keyword_embed), val)
    assert m["valid_refused"] == 0.0 and m["linear"] == 1.0


# ------------------------------------------------------------------------------------- runs
class _RefuseAll(Grounder):
    def __init__(self) -> None:
        super().__init__("classifier", np.zeros((len(LABELS), 8)), np.zeros(len(LABELS)), 2.0)


def _grounded_fake_run(encoder, grounder: Grounder) -> LoadedRun:
    spec = ModelSpec(pose_features=3 * 50 * 3, embed_dim=encoder.dim, n_select=3, out_dim=3, hidden=(16,), window=50)
    torch.manual_seed(0)
    model = build_model(spec)
    model.fitted.fill_(1.0)
    canon = grounded_bags().canonical
    run = Run(Path("fake-run"), {"train": {"language": {"variant": "grounded"}}, "canonical": canon}, model.eval(),
              torch.device("cpu"))
    return LoadedRun(run, TABLETOP_WINDOW, encoder, BOX_CLASSES, "tabletop", grounder)


def test_a_grounded_instruction_reaches_the_network_as_its_class_prototype(fake_encoder):
    g = fit_grounder(TRAIN, fake_encoder.encode, "classifier", 1e-6)  # the fake encoder: training texts only
    lr = _grounded_fake_run(fake_encoder, g)
    d = decide(lr, ["go round in a circle"])[0]
    assert not d.refused and d.grounded_as == "circular"
    assert np.array_equal(d.embedding, fake_encoder.encode([grounded_bags().canonical["circular"]])[0])


def test_eval_rows_count_refusals(fake_encoder):
    lr = _grounded_fake_run(fake_encoder, _RefuseAll())
    eps = generate_episodes(TabletopDataConfig(episodes=2, seed=2))
    w = tabletop_windows(eps.positions, eps.classes, np.random.default_rng(0), TABLETOP_WINDOW, n_classes=3)
    d = decide(lr, ["anything at all"])[0]
    assert d.refused
    row, p = score_decision(lr, w, 0, d)
    assert row["success"] == 0.0 and row["refused"] == 1.0 and p is None
    row, _ = score_decision(lr, w, None, d)
    assert row["success"] == 1.0 and row["refused"] == 1.0


def test_a_refused_instruction_never_moves_the_arm(fake_encoder, small_data, monkeypatch):
    import ladybot.experiments.grasp as grasp
    from ladybot.language.instructions import Instruction
    from ladybot.sim.controller import ControllerConfig

    def no_episode(*a, **k):
        raise AssertionError("a refused instruction ran an episode")

    def no_env(*a, **k):
        raise AssertionError("a refused instruction built an environment (and its scene)")

    monkeypatch.setattr(grasp, "rollout", no_episode)
    monkeypatch.setattr(grasp, "make_grasp_env", no_env)
    lr = _grounded_fake_run(fake_encoder, _RefuseAll())
    ins = [Instruction("linear", "what is the weather like", "user"), Instruction("none", "bring me coffee", "user")]
    settings = grasp.RowSettings("model", "none", 2, 0, ControllerConfig())
    rows, episodes, env, lat = grasp._run_rows(lr, small_data[0], ins, settings)
    assert env is None and lat == []
    assert [e["outcome"] for e in episodes] == ["refused"] * 4
    assert all(e["max_joint_speed"] == 0.0 and e["held"] is None for e in episodes)
    assert [(r["success"], r["refused"]) for r in rows] == [(0.0, 1.0), (1.0, 1.0)]
    p = grasp.LaDyNetPredictor(lr, "make tea")
    with pytest.raises(LadybotError, match="refused"):
        p.predict(np.zeros((3, 51, 3)), 0.1)


def test_the_grounded_grasp_suite_reports_every_instruction_and_a_refusal_keeps_the_arm_home(
        fake_encoder, small_data, monkeypatch):
    import ladybot.experiments.grasp as grasp
    import ladybot.experiments.grasp_grounded as gg

    def no_episode(*a, **k):
        raise AssertionError("a refused instruction ran an episode or built an environment")

    monkeypatch.setattr(grasp, "rollout", no_episode)
    monkeypatch.setattr(grasp, "make_grasp_env", no_episode)
    lr = _grounded_fake_run(fake_encoder, _RefuseAll())
    monkeypatch.setattr(gg, "suite_setup", lambda run, data, device: (lr, {"hash": "h"}, None, None))
    monkeypatch.setattr(gg, "_config", lambda *a: {})  # the fake run has no training config
    res = gg.grounded_grasp_suite("run", small_data[0], sequences=2, progress=False)
    ins = gg.grounded_instructions()
    assert [r["instruction"] for r in res["rows"]] == [i.text for i in ins] * 2
    assert [r["noise"] for r in res["rows"]] == ["none"] * 5 + ["high"] * 5
    assert [i.cls for i in ins] == ["linear", "circular", "rest", "circular", "none"]
    assert all(r["refused"] == 1.0 and r["arm_moved"] == 0 for r in res["rows"])
    assert [r["success"] for r in res["rows"]] == [0.0, 0.0, 0.0, 0.0, 1.0] * 2  # refusing is right for none only
    table = gg.grounded_grasp_table(res["rows"])
    assert table.count("| 0 of 2 |") == 10 and "| none | high | 1.00 |" in table and "2/2 (" in table
    pooled = gg.pooled_rows([res["rows"], res["rows"]])
    assert [r["sequences"] for r in pooled] == [4] * 10 and pooled[-1]["success"] == 1.0
    assert pooled[-1]["success_ci"][0] > gg.pooled_rows([res["rows"]])[-1]["success_ci"][0]  # more sequences, tighter


def test_only_the_bag_variant_records_augmentation(tmp_path, fake_encoder, small_data):
    for v in ("bag", "no-bag", "no-language"):
        cfg = resolve_config(get_task("tabletop"), "quick", variant=v, epochs=1, batch_size=4096, device="cpu", threads=1)
        train(get_task("tabletop"), small_data[0], tmp_path / v, cfg, encoder=fake_encoder, progress=False)
        rec = json.loads((tmp_path / v / "config.json").read_text())["train"]["language"]
        assert ("text_noise" in rec and "text_mix" in rec) == (v == "bag")
        assert "grounding_encoder" not in rec  # recorded by the grounded variant only
    with pytest.raises(LadybotError, match="bag variant only"):
        resolve_config(get_task("tabletop"), "quick", variant="no-bag", text_noise=0.1)
    with pytest.raises(LadybotError, match="unknown variant"):
        resolve_config(get_task("hands"), "quick", variant="grounded")


# ------------------------------------------------------------------------------------- encoders
@pytest.mark.slow
def test_minilm_grounder_on_the_validation_sentences():
    """MiniLM with the shipped method, on validation (the set it was chosen on)."""
    from ladybot.language.decisions import fit_run_grounder
    from ladybot.language.encoders import make_encoder

    g = fit_run_grounder(make_encoder("minilm"))
    val = g.info["val"]
    assert val["negation"] >= 0.93 and val["none"] >= 0.9 and val["valid_refused"] <= 0.03
    assert all(val[c] >= 0.94 for c in BOX_CLASSES)


@pytest.mark.slow
def test_the_shipped_mpnet_grounder_on_the_validation_sentences(tmp_path):
    """The grounded variant's default (MPNet), through a run's prepare/load path, on validation."""
    from ladybot.language.decisions import run_grounder
    from ladybot.language.encoders import make_encoder
    from ladybot.tasks.grounded import prepare_run
    from ladybot.training.config import LanguageConfig

    rec = prepare_run(tmp_path, make_encoder("minilm"), LanguageConfig(variant="grounded"))
    assert rec["encoder"].startswith("mpnet-") and rec["typos"]
    g = run_grounder(tmp_path, {"train": {"language": {"variant": "grounded"}}}, make_encoder("minilm"))
    assert g.encoder.name == "mpnet"
    val = g.info["val"]
    assert val["negation"] >= 0.95 and val["none"] >= 0.95 and val["valid_refused"] <= 0.02
    assert all(val[c] >= 0.97 for c in BOX_CLASSES)
    (d,) = g.ground(["Pick up the box moving striaght"], g.encoder.encode)  # a val typo
    assert d.cls == "linear" and "read as 'straight'" in d.reason


# ------------------------------------------------------------------------------------- hands
def test_hand_runs_refuse_words_that_name_neither_action():
    from conftest import FakeEncoder

    from ladybot.language.action_refusal import fit_action_refuser

    enc = FakeEncoder(dim=256)  # random but fixed embeddings: the training sentences are separable
    r = fit_action_refuser(enc)
    spec = ModelSpec(pose_features=20 * 63, embed_dim=enc.dim, n_select=2, out_dim=63, hidden=(8,), window=20)
    run = Run(Path("fake-hands"), {"train": {"language": {"variant": "bag"}}}, build_model(spec).eval(), torch.device("cpu"))
    lr = LoadedRun(run, TABLETOP_WINDOW, enc, ("high_five", "toast_wine"), "hands", r)
    yes, no = decide(lr, ["Slap me a high five", "Wave goodbye"])  # both training sentences
    assert not yes.refused and np.array_equal(yes.embedding, enc.encode(["Slap me a high five"])[0])
    assert no.refused and no.embedding is None and "neither action" in no.reason


def test_the_hand_control_scores_each_window_under_the_other_actions_words():
    from ladybot.predictors.network import Prediction
    from ladybot.tasks.base import Fold, FoldEval
    from ladybot.tasks.hands import other_words_control
    from ladybot.windows.base import Windows

    b = 4  # windows 0, 1: high five; 2, 3: toast
    valid = np.array([[1, 0], [1, 0], [0, 1], [0, 1]], bool)
    w = Windows(x=np.zeros((b, 1, 20, 63), np.float32), lookahead_s=np.ones(b, np.float32), valid=valid,
                label=np.tile([0, 1], (b, 1)), target=np.zeros((b, 2, 63), np.float32), future=np.zeros((b, 2, 63)),
                anchor=np.zeros((b, 1, 63)), episode=np.zeros(b, np.int64), frame=np.zeros(b, np.int64),
                lookahead=np.ones(b, np.int64))

    def pred(choice):
        return Prediction(np.eye(2)[choice], np.array(choice), np.zeros((b, 63)))

    follows_words = {("canonical", "high_five"): pred([0, 0, 0, 0]), ("canonical", "toast_wine"): pred([1, 1, 1, 1])}
    e = FoldEval(Fold("1"), w, [], follows_words, {}, {})
    assert other_words_control(e, ("high_five", "toast_wine")) == (0.0, 0.0)
    follows_hand = {k: pred([0, 0, 1, 1]) for k in follows_words}
    e = FoldEval(Fold("1"), w, [], follows_hand, {}, {})
    assert other_words_control(e, ("high_five", "toast_wine"))[0] == 1.0
