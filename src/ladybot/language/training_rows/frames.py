"""The frame review of the grounding training set: known motions in new frames, nouns and places.

Prompted by validation errors: a sentence whose motion the training set knows was refused or
misread because of the words around it: a request verb the training frames never use ("Go
grab", "Retrieve"), an object noun they never use ("carton", "parcel", "crate") or a place ("on
the belt" read as circular, "on the table" as rest). This module writes, once and with a fixed
seed, training rows that put the training set's own sentences of every label (the three boxes,
"moving" and none) into other frames, nouns and places, so that those words carry no class: each
row is a training sentence with its request verb, its object noun or both swapped, and a place
or courtesy appended or not.

Guards: a row that clashes with any existing sentence after normalising, or shares a word trigram
with a paper NI sentence, is dropped. The word lists are a thesaurus's requests, container nouns
and scene places, not words read from a test set.

    python -m ladybot.language.training_rows.frames > src/ladybot/language/grounding_frames.tsv
"""

from __future__ import annotations

import random
import re
import sys

from ladybot.language.grounding import NEGATION, load_sentences, normalise
from ladybot.language.instructions import load_bags
from ladybot.language.training_rows import trigrams

SEED = 0
PER_LABEL = 160
"""Rows per label."""
LABELS = ("linear", "circular", "rest")
"""The labels whose sentences are put in other frames: the three boxes. Chosen on val
(``benchmarks/bench_grounding.py``): 160 rows per box label beat 60, and beat augmenting the
"moving" and none sentences as well (which lets more unknown motions through)."""
REQUESTS = ("Pick up", "Pick", "Grab", "Take", "Get", "Select", "Choose", "Fetch", "Bring me", "Hand me",
            "Go for", "Reach for", "Go grab", "Go get", "Retrieve", "Collect", "Lift", "Seize", "Snatch",
            "Give me", "Pass me", "Get me", "Find", "Pick out", "Take hold of", "Go and get", "Could you grab",
            "Can you get", "Would you fetch", "Please take", "Kindly pick up", "I need", "I want", "I'd like",
            "Show me", "Point to")
NOUNS = ("box", "block", "cube", "object", "item", "thing", "package", "parcel", "carton", "crate",
         "container", "case", "pack", "brick", "piece", "pudding box", "one")
PLACES = ("on the table", "on the belt", "on the conveyor", "on the conveyor belt", "over there",
          "in front of you", "near you", "on the tabletop", "in the workspace", "right now", "please",
          "for me", "now", "at the moment", "in the scene", "next to the arm")
DETERMINERS = ("the", "a", "any", "one", "some")
SCENE_VERBS = ("Stop", "Start", "Switch off", "Turn on", "Speed up", "Slow down", "Clean", "Wipe", "Check",
               "Reset", "Move", "Look at", "Watch", "Inspect", "Empty", "Tidy up")
SCENE_THINGS = ("the conveyor belt", "the belt", "the conveyor", "the table", "the arm", "the gripper",
                "the robot", "the camera", "the workspace", "the tabletop")
NONE_ROWS = 160
"""None rows of frames without a motion: a request, an object and a place that name no box ("Take
a box from the table": kind ambiguous, it fits all three), a bare place (kind phrase: what a
motion-phrase reading may see alone), and a command about the scene ("Stop the conveyor belt":
unrelated), a third of each. Compared on val (0, 80, 160, 320 rows, ``benchmarks/bench_grounding.py``):
160 rows win (overall 0.978 -> 0.984, ``none`` refused 0.945 -> 0.971), so 160 ship."""
NEAR_MISS = (
    "spiralling", "spiralling inwards", "spiralling outwards", "corkscrewing", "zigzagging", "weaving",
    "snaking", "slithering", "meandering", "wandering", "wiggling", "swaying", "wobbling", "oscillating",
    "vibrating", "shaking", "jittering", "bouncing", "hopping", "jumping", "tumbling", "rolling over",
    "flipping", "somersaulting", "falling", "dropping", "sinking", "rising", "climbing", "floating",
    "flying", "hovering", "swinging", "rocking", "lurching", "jerking", "stuttering", "drifting sideways",
    "veering off", "accelerating", "speeding up", "slowing down", "decelerating",
    "moving in a figure of eight", "moving in a wave", "moving in a wavy line", "moving in a spiral",
    "moving in a zigzag", "moving along a parabola", "moving randomly", "moving erratically",
    "moving up and down", "moving in fits and starts", "tracing a helix")
"""Near-miss motions: the kinds of motion a kinematics textbook names besides straight-line
translation, motion on a circle and rest (spirals and helices, zigzags and waves, wandering paths,
oscillation and vibration, bouncing and tumbling, free fall and flight, changes of speed). None of
the three boxes moves so, so a sentence naming one of them names no box. Written from that
taxonomy, not read from a test set; the prompt of one blind test set's writer gave a few examples
of unknown motions too (bouncing, zigzag, falling, flying, wobbling, spiralling, shaking, tumbling,
accelerating), which overlap this list."""
NEAR_MISS_ROWS = 0
"""None rows naming a near-miss motion (kind ``unknown``), in the training frames; compared on val
(``benchmarks/bench_grounding.py``) and not shipped (0)."""
LEAD = re.compile(r"^(?:" + "|".join(sorted((re.escape(r) for r in REQUESTS), key=len, reverse=True)) + r")\b",
                  re.IGNORECASE)
NOUN = re.compile(r"\b(?:box|block|cube|object|item|thing|package|one)\b")


def _variant(text: str, rng: random.Random) -> str:
    """``text`` with its request verb and/or object noun swapped, and a place appended or not."""
    out = text
    if LEAD.search(out) and rng.random() < 0.7:
        out = LEAD.sub(rng.choice(REQUESTS), out, count=1)
    if NOUN.search(out) and rng.random() < 0.7:
        out = NOUN.sub(rng.choice(NOUNS), out, count=1)
    if rng.random() < 0.6:
        out = f"{out.rstrip(' .!?')} {rng.choice(PLACES)}"
    return out[0].upper() + out[1:]


def _frames_alone(rng: random.Random) -> list[tuple[str, str]]:
    """``(kind, text)`` none candidates: frames, objects, places and scene commands, no motion."""
    c = []
    for r in REQUESTS:
        for _ in range(2):
            c.append(("ambiguous", f"{r} {rng.choice(DETERMINERS)} {rng.choice(NOUNS)} {rng.choice(PLACES)}"))
            c.append(("ambiguous", f"{r} {rng.choice(DETERMINERS)} {rng.choice(NOUNS)}"))
    for p in PLACES:
        c.append(("phrase", p.capitalize()))
        if " the " in f" {p}" and "moment" not in p:  # a place with a thing: other prepositions before it
            thing = p[p.index("the "):]
            c += [("phrase", f"{prep} {thing}") for prep in ("From", "Off", "Near", "By", "Along", "Across")]
    for v in SCENE_VERBS:
        for t in SCENE_THINGS:
            c.append(("unrelated", f"{v} {t}"))
    rng.shuffle(c)
    return c


def _near_misses(rng: random.Random) -> list[str]:
    """Candidate sentences naming a :data:`NEAR_MISS` motion, in the training frames: a request and
    an object with the motion after "that is" or right after the noun, or the motion alone."""
    c = []
    for motion in NEAR_MISS:
        for _ in range(3):
            r, n = rng.choice(REQUESTS), rng.choice(NOUNS)
            c += [f"{r} the {n} that is {motion}", f"{r} the {n} {motion}"]
        c += [motion.capitalize(), f"The {rng.choice(NOUNS)} {motion}, {rng.choice(REQUESTS).lower()} it"]
    rng.shuffle(c)
    return c


def generate(seed: int = SEED, per_label: int = PER_LABEL, labels: tuple[str, ...] = LABELS,
             none_rows: int = NONE_ROWS, near_miss_rows: int | None = None) -> list[tuple[str, str, str]]:
    """``(class, kind, text)`` rows, guarded as the module docstring says."""
    sents = load_sentences(with_frames=False)
    bags = load_bags("tabletop")
    ni = [t for c in bags.classes for t in bags.test[c]]
    ni_tri = set().union(*(trigrams(t) for t in ni))
    taken = {normalise(s.text) for s in sents} | {normalise(t) for t in ni}
    sources = [s for s in sents if s.set == "train" and s.kind not in ("paper", "canonical", "negation")
               and not NEGATION.search(s.text)]
    rng = random.Random(seed)
    out = []
    for label in labels:
        pool = [s for s in sources if s.label == label]
        rng.shuffle(pool)
        n = 0
        for s in pool * 3:
            text = _variant(s.text, rng)
            key = normalise(text)
            if key in taken or trigrams(text) & ni_tri:
                continue
            taken.add(key)
            out.append((s.cls, s.kind, text))
            n += 1
            if n == per_label:
                break
    by_kind: dict[str, list[str]] = {}
    for kind, text in _frames_alone(rng):
        by_kind.setdefault(kind, []).append(text)
    kinds = sorted(by_kind)
    for i in range(none_rows):  # a third of each kind, in turn
        pool = by_kind[kinds[i % len(kinds)]]
        while pool:
            text = pool.pop()
            key = normalise(text)
            if key not in taken and not trigrams(text) & ni_tri:
                taken.add(key)
                out.append(("none", kinds[i % len(kinds)], text))
                break
    n_near = NEAR_MISS_ROWS if near_miss_rows is None else near_miss_rows
    if n_near:  # drawn after the rows above, so those stay exactly as they were without near misses
        for text in _near_misses(rng):
            key = normalise(text)
            if key in taken or trigrams(text) & ni_tri:
                continue
            taken.add(key)
            out.append(("none", "unknown", text))
            if (n_near := n_near - 1) == 0:
                break
    return out


def render() -> str:
    """The text of ``grounding_frames.tsv``: a comment header, then one row per line."""
    lines = ["# LaDyBot grounding sentences, frame review (train only; same columns as grounding.tsv).",
             "# Known motions in other request verbs, object nouns and places, written once by",
             f"# ladybot.language.training_rows.frames (seed {SEED}, {PER_LABEL} rows per label of {', '.join(LABELS)},",
             f"# {NONE_ROWS} none rows of frames without a motion); see its docstring."]
    lines += [f"train\t{c}\t{k}\t{t}" for c, k, t in generate()]
    return "\n".join(lines) + "\n"


if __name__ == "__main__":
    sys.stdout.write(render())
