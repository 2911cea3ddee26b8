"""The vocabulary review of the grounding training set: thesaurus words for each motion, in frames.

Prompted by the known failure on the paper's linear NI 4 ("... a straightforward motion", read as
the generic "moving"): the training sentences knew too few words for each motion. This module
writes, once and with a fixed seed, training rows for the synonyms a thesaurus gives for
straight-line, circular and rest motion (and, so that a new motion word is not taken for a known
one, for motions and properties the robot does not know), each word in a few sentence frames.

Guards (so that the held-out sets stay held out):
- no word that appears in the test set and in no train/val sentence is used (those words stay a
  test of generalisation);
- a generated row sharing any word trigram with a paper NI sentence is dropped, and so is any
  row that clashes with a val/test sentence after normalising; the NI sentences' own verbs
  ("proceeding", "progressing", "displaying", "engaged") are not in the lists. "straightforward"
  is (a thesaurus gives it for straight), so the paper's NI 4 figure after this review is
  weaker evidence than the others: a reader should weigh it so.

    python -m ladybot.language.training_rows.vocab > src/ladybot/language/grounding_vocab.tsv

The guards read today's sentence sets; ``tests/test_training_rows.py`` checks that the committed
file is what this writes (a new held-out set whose words would change the rows fails it).
"""

from __future__ import annotations

import random
import sys

from ladybot.language.grounding import load_sentences, normalise
from ladybot.language.instructions import load_bags
from ladybot.language.training_rows import trigrams

SEED = 0
PER_CLASS = 250
"""Rows drawn per box class (none: the same), from the full product of frames and words."""
VERBS = ("Pick", "Grab", "Take", "Get", "Select", "Choose", "Fetch", "Pick up", "Bring me", "Hand me",
         "Go for", "Reach for", "Please pick", "Could you take", "I want")
OBJECTS = ("box", "block", "cube", "object", "item", "thing", "one", "package")

# (third person verb, -ing form) and the path phrases they combine with
LINEAR_VERBS = (("moves", "moving"), ("slides", "sliding"), ("glides", "gliding"), ("travels", "travelling"),
                ("goes", "going"), ("heads", "heading"), ("runs", "running"), ("drifts", "drifting"),
                ("advances", "advancing"), ("rolls along", "rolling along"), ("is pushed", "pushed"),
                ("cruises", "cruising"), ("shoots", "shooting"), ("darts", "darting"))
LINEAR_PATHS = ("straight", "straight ahead", "straight on", "dead ahead", "dead straight", "in a line",
                "along a line", "in a straight line", "in a beeline", "as the crow flies", "straightforwardly",
                "in an undeviating line", "on an unswerving course", "rectilinearly", "linearly",
                "on a straight course", "along a straight track", "in one direction", "forward in a line",
                "along a ruler-straight path", "undeviatingly", "unswervingly", "on a level straight path")
LINEAR_ADJ = ("straight", "straightforward", "undeviating", "unswerving", "rectilinear", "linear",
              "straight-line", "unbending", "one-directional", "beeline")
CIRCULAR_VERBS = (("circles", "circling"), ("spins", "spinning"), ("whirls", "whirling"), ("twirls", "twirling"),
                  ("orbits", "orbiting"), ("revolves", "revolving"), ("rotates", "rotating"), ("loops", "looping"),
                  ("swirls", "swirling"), ("wheels", "wheeling"), ("turns", "turning"), ("gyrates", "gyrating"),
                  ("moves", "moving"), ("goes", "going"), ("travels", "travelling"), ("curves", "curving"))
CIRCULAR_PATHS = ("around", "round", "round about", "in a circle",
                  "in circles", "round and round", "around and around", "in a loop", "in loops",
                  "around a centre", "around a point", "in a ring", "along a curve", "on a circular track",
                  "in an orbit", "circularly", "in a round path", "round in a circle", "on a curved path",
                  "around in a circle", "in a circular route", "along a round course", "rotationally")
CIRCULAR_ADJ = ("circular", "round", "rotary", "rotating", "orbital", "spinning", "whirling", "looping",
                "curving", "curved", "ring-shaped", "revolving", "rotational")
REST_STATES = ("still", "stationary", "motionless", "immobile", "static", "unmoving", "at rest",
               "at a standstill", "idle", "parked", "resting", "sitting still", "standing still",
               "frozen in place", "fixed in place", "stopped", "halted", "dormant", "stable in one spot",
               "stuck in place", "in one place", "steady in place", "lying still", "motionless on the table")
REST_VERBS = ("stays put", "stays still", "stands still", "sits still", "remains still", "keeps still",
              "rests", "stays in place", "remains in place", "holds still", "stays where it is",
              "remains stationary", "sits there", "lies still", "stays motionless")
REST_ADJ = ("still", "stationary", "motionless", "immobile", "static", "unmoving", "idle", "parked",
            "resting", "stopped", "halted", "dormant", "frozen", "fixed", "standing")
UNKNOWN = ("bouncing", "hopping", "jumping", "falling", "flying", "floating", "shaking", "vibrating",
           "wobbling", "zigzagging", "climbing", "rising upwards", "rolling over", "flipping over",
           "swinging back and forth", "oscillating", "shrinking", "growing", "melting", "glowing",
           "flashing", "changing colour", "sliding sideways and back", "jittering", "quivering", "leaping")
PROPERTIES = ("red", "green", "blue", "white", "black", "orange", "purple", "heaviest", "lightest", "smallest",
              "largest", "tallest", "wooden", "plastic", "shiny", "striped", "leftmost", "rightmost", "farthest",
              "square", "oldest", "newest", "dirty", "clean", "soft", "empty", "full", "open")


def _clause_rows(clause: str, phrase_kind: str, plain_kind: str, rng: random.Random) -> list[tuple[str, str]]:
    """"That <clause>" alone, then three requests for an object "that <clause>"."""
    out = [(phrase_kind, f"That {clause}")]
    for _ in range(3):
        out.append((plain_kind, f"{rng.choice(VERBS)} the {rng.choice(OBJECTS)} that {clause}"))
    return out


def _rows(cls: str, rng: random.Random) -> list[tuple[str, str]]:
    """``(kind, text)`` candidates of one class, shuffled."""
    c = []
    if cls in ("linear", "circular"):
        verbs, paths, adjs = ((LINEAR_VERBS, LINEAR_PATHS, LINEAR_ADJ) if cls == "linear"
                              else (CIRCULAR_VERBS, CIRCULAR_PATHS, CIRCULAR_ADJ))
        for third_person, ving in verbs:
            for p in paths:
                c.append(("phrase", f"That {third_person} {p}"))
                c.append(("phrase", f"{ving.capitalize()} {p}"))
                for _ in range(2):
                    c.append(("plain", f"{rng.choice(VERBS)} the {rng.choice(OBJECTS)} that {third_person} {p}"))
                    c.append(("plain", f"{rng.choice(VERBS)} the {rng.choice(OBJECTS)} {ving} {p}"))
        for a in adjs:
            for noun in ("motion", "movement", "path", "trajectory", "course", "route"):
                c.append(("phrase", f"With a {a} {noun}"))
                c.append(("plain", f"{rng.choice(VERBS)} the {rng.choice(OBJECTS)} with a {a} {noun}"))
                c.append(("plain", f"{rng.choice(VERBS)} the {rng.choice(OBJECTS)} on a {a} {noun}"))
                c.append(("plain", f"{rng.choice(VERBS)} the {rng.choice(OBJECTS)} whose {noun} is {a}"))
    elif cls == "rest":
        for s in REST_STATES:
            c += _clause_rows(f"is {s}", "phrase", "plain", rng)
        for v in REST_VERBS:
            c += _clause_rows(v, "phrase", "plain", rng)
        for a in REST_ADJ:
            for _ in range(3):
                c.append(("plain", f"{rng.choice(VERBS)} the {a} {rng.choice(OBJECTS)}"))
    else:
        for u in UNKNOWN:
            c += _clause_rows(f"is {u}", "unknown", "unknown", rng)
        for p in PROPERTIES:
            for _ in range(2):
                c.append(("unknown", f"{rng.choice(VERBS)} the {p} {rng.choice(OBJECTS)}"))
    rng.shuffle(c)
    return c


def generate(seed: int = SEED, per_class: int = PER_CLASS) -> list[tuple[str, str, str]]:
    """``(class, kind, text)`` rows, guarded as the module docstring says."""
    sents = load_sentences(with_vocab=False, with_frames=False)
    bags = load_bags("tabletop")
    ni = [t for c in bags.classes for t in bags.test[c]]
    ni_tri = set().union(*(trigrams(t) for t in ni))
    taken = {normalise(s.text) for s in sents} | {normalise(t) for t in ni}
    seen = set().union(*(set(normalise(s.text).split()) for s in sents if s.set != "test"))
    test_only = set().union(*(set(normalise(s.text).split()) for s in sents if s.set == "test")) - seen
    rng = random.Random(seed)
    out = []
    for cls in ("linear", "circular", "rest", "none"):
        n = 0
        for kind, text in _rows(cls, rng):
            key = normalise(text)
            if key in taken or trigrams(text) & ni_tri or set(key.split()) & test_only:
                continue
            taken.add(key)
            out.append((cls, kind, text))
            n += 1
            if n == per_class:
                break
    return out


def render() -> str:
    """The text of ``grounding_vocab.tsv``: a comment header, then one row per line."""
    lines = ["# LaDyBot grounding sentences, vocabulary review (train only; same columns as grounding.tsv).",
             "# Prompted by the known paper NI 4 failure: thesaurus words per motion in frames, written once by",
             f"# ladybot.language.training_rows.vocab (seed {SEED}, {PER_CLASS} rows per class); see its docstring."]
    lines += [f"train\t{cls}\t{kind}\t{text}" for cls, kind, text in generate()]
    return "\n".join(lines) + "\n"


if __name__ == "__main__":
    sys.stdout.write(render())
