"""The grounder's training sentences, composed from a motion lexicon and sentence frames.

Each sentence comes with what it means: the set of boxes it is consistent with (a subset of
linear, circular, rest) and whether it asks for a box at all. The meaning is computed from the
sentence's structure, never read off its words by the grounder: a motion phrase denotes a set
(straight: {linear}, round: {circular}, still: {rest}, moving: {linear, circular}, a motion no
box makes: {}), a negation is the complement among the three boxes, a head with a negated
clause the intersection ("the moving one that is not circling": {linear}), "or" the union and
"neither ... nor" the complement of the union; a property the robot cannot see (colour, size,
weight, left / right) is consistent with no box; a request for something other than a box asks
for none. The lexicon's words come from a thesaurus's entries for straight-line, circular and
no motion and a kinematics textbook's other motions (spirals, oscillation, free fall, changes of
speed), not from any test sentence: :func:`compose` drops every sentence that uses a word only the
test set has, or that equals a held-out sentence after normalising.

The lexicon and frames grew once after reading the errors of the ``val`` third (not the
calibration third, not the test set): "whose path is ..." and "either ... or" frames, heads such
as "among the moving boxes", rest verbs ("goes nowhere", "just sits there"), request leads
("hey robot"), and more properties and unknown motions; so the val figures of
``results/grounder_val.json`` are somewhat optimistic, the calibration and test ones are not.

Seeded and deterministic: ``compose(seed)`` returns the same rows on every machine.
"""

from __future__ import annotations

import random
from collections.abc import Iterable

ALL = frozenset({"linear", "circular", "rest"})
NOTHING: frozenset[str] = frozenset()

# Motion lexicon: (third person, base, -ing) verb forms with the paths they take, states
# ("is <state>") and adjectives ("the <adj> box"), per motion; "unknown" names motions no box makes.
_LIN_VERBS = (("moves", "move", "moving"), ("slides", "slide", "sliding"), ("glides", "glide", "gliding"),
              ("travels", "travel", "travelling"), ("goes", "go", "going"), ("heads", "head", "heading"),
              ("runs", "run", "running"), ("drifts", "drift", "drifting"), ("rolls", "roll", "rolling"),
              ("cruises", "cruise", "cruising"), ("shifts", "shift", "shifting"), ("advances", "advance", "advancing"))
_LIN_PATHS = ("straight", "straight ahead", "in a straight line", "in a line", "along a line", "along a straight path",
              "linearly", "on a straight track", "in one direction", "dead straight", "in a beeline", "straight on",
              "on a straight course", "along a straight line", "in a direct line", "forward in a line")
_CIRC_VERBS = (("circles", "circle", "circling"), ("spins", "spin", "spinning"), ("whirls", "whirl", "whirling"),
               ("orbits", "orbit", "orbiting"), ("revolves", "revolve", "revolving"), ("rotates", "rotate", "rotating"),
               ("loops", "loop", "looping"), ("swirls", "swirl", "swirling"), ("turns", "turn", "turning"),
               ("moves", "move", "moving"), ("goes", "go", "going"), ("travels", "travel", "travelling"),
               ("twirls", "twirl", "twirling"), ("wheels", "wheel", "wheeling"))
_CIRC_PATHS = ("around", "round", "in a circle", "in circles", "round and round", "around and around", "in a loop",
               "in loops", "around a point", "in a ring", "on a circular path", "circularly", "along a circle",
               "in an orbit", "around in a circle", "on a round track")
_CIRC_BARE = ("circles", "spins", "whirls", "orbits", "revolves", "rotates", "loops", "swirls", "twirls")
_REST_VERBS = (("stays put", "stay put", "staying put"), ("stands still", "stand still", "standing still"),
               ("sits still", "sit still", "sitting still"), ("rests", "rest", "resting"),
               ("remains in place", "remain in place", "remaining in place"), ("stays still", "stay still", "staying still"),
               ("keeps still", "keep still", "keeping still"), ("lies still", "lie still", "lying still"),
               ("stays where it is", "stay where it is", "staying where it is"), ("sits there", "sit there", "sitting there"),
               ("lies there", "lie there", "lying there"), ("just sits there", "just sit there", "just sitting there"),
               ("holds its position", "hold its position", "holding its position"), ("keeps its place", "keep its place",
               "keeping its place"), ("stays at rest", "stay at rest", "staying at rest"), ("waits in place", "wait in place",
               "waiting in place"), ("does nothing", "do nothing", "doing nothing"), ("stays parked", "stay parked",
               "staying parked"), ("remains motionless", "remain motionless", "remaining motionless"),
               ("goes nowhere", "go nowhere", "going nowhere"), ("stays on the spot", "stay on the spot", "staying on the spot"))
_MOVING_VERBS = (("moves", "move", "moving"), ("travels", "travel", "travelling"), ("goes somewhere", "go anywhere",
                 "going somewhere"), ("changes position", "change position", "changing position"),
                 ("is on the move", "be on the move", "being on the move"), ("budges", "budge", "budging"))
_UNKNOWN_VERBS = (("bounces", "bounce", "bouncing"), ("zigzags", "zigzag", "zigzagging"), ("wobbles", "wobble", "wobbling"),
                  ("falls", "fall", "falling"), ("flies", "fly", "flying"), ("jumps", "jump", "jumping"),
                  ("shakes", "shake", "shaking"), ("vibrates", "vibrate", "vibrating"), ("hops", "hop", "hopping"),
                  ("spirals", "spiral", "spiralling"), ("tumbles", "tumble", "tumbling"), ("floats", "float", "floating"),
                  ("rises", "rise", "rising"), ("sinks", "sink", "sinking"), ("oscillates", "oscillate", "oscillating"),
                  ("swings back and forth", "swing back and forth", "swinging back and forth"),
                  ("goes up and down", "go up and down", "going up and down"), ("speeds up", "speed up", "speeding up"),
                  ("slows down", "slow down", "slowing down"), ("accelerates", "accelerate", "accelerating"),
                  ("wiggles", "wiggle", "wiggling"), ("weaves", "weave", "weaving"), ("snakes", "snake", "snaking"),
                  ("hovers", "hover", "hovering"), ("moves in a figure eight", "move in a figure eight",
                  "moving in a figure eight"), ("moves in a wavy line", "move in a wavy line", "moving in a wavy line"),
                  ("melts", "melt", "melting"), ("churns", "churn", "churning"), ("strays", "stray", "straying"),
                  ("wanders", "wander", "wandering"), ("drops", "drop", "dropping"), ("climbs", "climb", "climbing"),
                  ("glows", "glow", "glowing"), ("flashes", "flash", "flashing"), ("shrinks", "shrink", "shrinking"),
                  ("grows", "grow", "growing"), ("trembles", "tremble", "trembling"), ("lurches", "lurch", "lurching"),
                  ("teleports", "teleport", "teleporting"), ("dances", "dance", "dancing"), ("swerves", "swerve", "swerving"),
                  ("jitters", "jitter", "jittering"), ("flips over", "flip over", "flipping over"),
                  ("sways", "sway", "swaying"), ("rocks", "rock", "rocking"), ("meanders", "meander", "meandering"))
STATES = {"rest": ("still", "stationary", "motionless", "at rest", "immobile", "static", "unmoving", "idle", "stopped",
                   "parked", "at a standstill", "not going anywhere", "standing still", "fixed in place", "halted"),
          "moving": ("moving", "in motion", "on the move", "mobile", "travelling")}
ADJECTIVES = {"linear": ("straight", "linear", "straight-moving", "linearly moving", "sliding", "straight-line",
                         "rectilinear", "gliding"),
              "circular": ("circular", "circling", "orbiting", "rotating", "spinning", "revolving", "looping",
                           "whirling", "round-moving", "circularly moving"),
              "rest": ("still", "stationary", "motionless", "static", "idle", "unmoving", "resting", "parked", "stopped"),
              "moving": ("moving", "travelling", "mobile"),
              "unknown": ("bouncing", "zigzagging", "wobbling", "falling", "flying", "shaking", "vibrating", "spiralling",
                          "tumbling", "floating", "swinging", "accelerating", "hopping", "oscillating")}
PROPERTIES = ("red", "green", "blue", "white", "black", "yellow", "orange", "purple", "heaviest", "lightest", "smallest",
              "largest", "biggest", "tallest", "wooden", "plastic", "metal", "shiny", "striped", "leftmost", "rightmost",
              "farthest", "nearest", "square", "cardboard", "oldest", "newest", "dirty", "clean", "soft", "empty", "full",
              "round", "cylindrical", "flat", "heavy", "light", "small", "big", "left", "right", "front", "back",
              "open", "closed", "wet", "broken", "new", "old", "pink", "brown", "grey", "golden", "labelled", "sealed",
              "star-shaped", "triangular", "oval", "spherical", "circular-shaped", "sticky", "fragile", "expensive",
              "cheap", "cold", "hot", "fancy", "plain", "middle", "second", "first", "last", "upper", "lower")
"""Properties the robot cannot see (it tracks motion only): a sentence naming one names no box.
"round" is a shape here, not a motion (the round box may go straight)."""
DENOTES = {"linear": frozenset({"linear"}), "circular": frozenset({"circular"}), "rest": frozenset({"rest"}),
           "moving": frozenset({"linear", "circular"}), "unknown": NOTHING}

REQUESTS = ("Pick", "Pick up", "Grab", "Take", "Get", "Select", "Choose", "Fetch", "Bring me", "Hand me", "Go for",
            "Reach for", "Please pick", "Could you take", "I want", "Can you grab", "I'd like", "Give me", "Please grab",
            "Kindly pick up", "Would you fetch", "Snatch", "Collect", "Retrieve", "Catch", "Lift", "Go get", "Pass me",
            "Get me", "Pick out", "I need", "Grab me", "Could you pick up", "Please get", "Take hold of", "Seize",
            "Hey, grab", "Hey robot, pick up", "Robot, take", "Okay, get", "Snag", "Nab", "Hand over", "Go and fetch",
            "I would like you to pick up", "Can you please get", "Would you mind grabbing", "Time to pick up",
            "Your task: grab", "Now pick", "Quickly grab", "Go pick up", "Fetch me", "Show me", "Point at", "Pluck")
OBJECTS = ("box", "block", "cube", "object", "item", "thing", "package", "parcel", "carton", "crate", "container",
           "case", "brick", "piece", "unit", "pudding box", "pack", "tin", "bundle", "one", "thing on the belt")
ENDINGS = ("", "", "", " please", ", please", " now", " for me", " quickly", " on the belt", " on the table",
           " over there", " on the conveyor", " right now", ", thanks", " if you can", " at once")
UNRELATED = ("What time is it", "Play some music", "Turn on the lights", "Tell me a joke", "What is the weather like",
             "Set an alarm for seven", "Open the door", "Call my mother", "How are you today", "Stop the conveyor belt",
             "Switch off the camera", "Clean the table", "Order a pizza", "Read me the news", "Water the plants",
             "Wipe the gripper", "Move the arm to the left", "Reset the robot", "Pour me a glass of water",
             "Bring me a coffee", "Pick up the phone", "Write an email", "Close the window", "Dance for me",
             "Wave hello", "Say something nice", "Count to ten", "Take a picture", "Go to sleep", "Show me the map",
             "Turn up the volume", "Lock the door", "What is two plus two", "Fold the laundry", "Charge your battery",
             "Start the timer", "Look at the camera", "Check the belt speed", "Shut down", "Hello there",
             "Thank you", "Good morning", "Is it going to rain", "Sing a song", "Find my keys", "Give me a hug")


def _forms(motion: str) -> list[tuple[str, str, str]]:
    """(third person, base, -ing) verb phrases of ``motion``."""
    if motion == "linear":
        return [(a + " " + p, b + " " + p, c + " " + p) for a, b, c in _LIN_VERBS for p in _LIN_PATHS]
    if motion == "circular":
        out = [(a + " " + p, b + " " + p, c + " " + p) for a, b, c in _CIRC_VERBS for p in _CIRC_PATHS]
        return out + [v for v in _CIRC_VERBS if v[0] in _CIRC_BARE]
    return list({"rest": _REST_VERBS, "moving": _MOVING_VERBS, "unknown": _UNKNOWN_VERBS}[motion])


MOTIONS = ("linear", "circular", "rest", "moving", "unknown")


class _Frames:
    """Sentence frames over the lexicon, each returning ``(text, boxes, asks)``."""

    def __init__(self, rng: random.Random) -> None:
        self.r = rng
        self.forms = {m: _forms(m) for m in MOTIONS}

    def pick(self, seq):
        return seq[self.r.randrange(len(seq))]

    def motion(self, weights=(3, 3, 3, 1, 1)) -> str:
        return self.r.choices(MOTIONS, weights=weights)[0]

    def vp(self, m: str) -> tuple[str, str, str]:
        return self.pick(self.forms[m])

    def negated(self, m: str) -> str:
        """A relative clause that negates motion ``m`` ("that doesn't go round")."""
        third, base, ing = self.vp(m)
        state = self.pick(STATES[m]) if m in STATES and self.r.random() < 0.4 else None
        if state is not None:
            return self.pick(("that is not ", "that isn't ", "which is not ", "that is never ", "that is no longer ")) + state
        return self._neg(third, base, ing)

    def _neg(self, third: str, base: str, ing: str) -> str:
        cue = self.pick(("doesn't", "does not", "doesnt", "never", "isn't", "is not", "isnt", "without", "won't", "is never"))
        verb = {"never": third, "isn't": ing, "is not": ing, "isnt": ing, "without": ing, "is never": ing}.get(cue, base)
        lead = "" if cue == "without" else self.pick(("that ", "that ", "which "))
        return f"{lead}{cue} {verb}"

    def positive(self, m: str) -> str:
        """A post-noun phrase naming motion ``m`` ("that slides straight", "going round")."""
        third, _, ing = self.vp(m)
        k = self.r.random()
        if m in STATES and k < 0.25:
            return self.pick(("that is ", "which is ", "that stays ", "")) + self.pick(STATES[m])
        return (self.pick(("that ", "which ", "that ")) + third) if k < 0.65 else ing

    def noun(self, m: str | None = None) -> str:
        """The object, with ``m``'s adjective before it when given."""
        obj = self.pick(OBJECTS)
        return f"{self.pick(ADJECTIVES[m])} {obj}" if m else obj

    def request(self, body: str) -> str:
        req = self.pick(REQUESTS)
        text = f"{req} {body}{self.pick(ENDINGS)}"
        if self.r.random() < 0.15:
            text = text.lower()
        return text + self.pick(("", "", ".", "!", "?" if req.startswith(("Could", "Can", "Would")) else "."))


def _plain(f: _Frames):
    m = f.motion()
    body = f"the {f.noun()} {f.positive(m)}" if f.r.random() < 0.7 else f"the {f.noun(m)}"
    return f.request(body), DENOTES[m], True


_SHAPES = {"linear": ("straight", "a straight line", "linear", "a line", "perfectly straight", "dead straight", "rectilinear"),
           "circular": ("circular", "a circle", "round", "a loop", "a ring", "an orbit", "curved all the way round")}


def _whose(f: _Frames):
    m = f.pick(("linear", "circular"))
    noun = f.pick(("path", "motion", "track", "route", "trajectory", "course", "movement"))
    return f.request(f"the {f.noun()} whose {noun} is {f.pick(_SHAPES[m])}"), DENOTES[m], True


def _negation(f: _Frames):
    m = f.motion((3, 3, 1, 3, 1))
    return f.request(f"the {f.noun()} {f.negated(m)}"), ALL - DENOTES[m], True


def _head_negation(f: _Frames):
    head, m = f.motion((1, 1, 1, 6, 0)), f.motion((3, 3, 2, 1, 1))
    kind = f.r.random()
    if kind < 0.4:
        body = f"the {f.noun(head)} {f.negated(m)}"
    elif kind < 0.6:
        body = f"the {f.noun()} {f.positive(head)} but {f.pick(('is not ', 'not ', 'never '))}{f.vp(m)[2]}"
    elif kind < 0.8:
        adj = f.pick(ADJECTIVES[m])
        body = f"the {f.pick(ADJECTIVES[head])} one, {f.pick(('not', 'rather than', 'but not', 'and not'))} the {adj} one"
    else:
        state = f.pick(STATES.get(head, ("there",)))
        group = f.pick((f"the {f.pick(ADJECTIVES[head])} {f.pick(OBJECTS)}es", f"the {f.pick(OBJECTS)}es that {f.vp(head)[1]}",
                        f"the two {f.pick(ADJECTIVES[head])} ones", f"the {f.pick(OBJECTS)}es {state}"))
        lead = f.pick(("Among", "Of", "Out of", "Between", "From"))
        return f"{lead} {group}, {f.request('the one ' + f.negated(m)).lower()}", DENOTES[head] - DENOTES[m], True
    return f.request(body), DENOTES[head] - DENOTES[m], True


def _not_the(f: _Frames):
    m = f.motion((3, 3, 3, 1, 0))
    adj = f.pick(ADJECTIVES[m])
    text = f.pick((f"Not the {adj} one", f"{f.pick(REQUESTS)} any {f.pick(OBJECTS)} but the {adj} one",
                   f"{f.pick(REQUESTS)} the one that is not the {adj} one", f"Not the {adj} {f.pick(OBJECTS)}",
                   f"{f.pick(REQUESTS)} one that isn't the {adj} one"))
    return text, ALL - DENOTES[m], True


def _two(f: _Frames) -> tuple[str, str]:
    a = f.motion((3, 3, 3, 1, 1))
    b = f.motion(tuple(0 if x == a else w for x, w in zip(MOTIONS, (3, 3, 3, 1, 1))))
    return a, b


def _neither(f: _Frames):
    a, b = _two(f)
    (a3, ab, ai), (b3, bb, bi) = f.vp(a), f.vp(b)
    body = f.pick((f"the {f.noun()} that neither {ab} nor {bb}", f"the {f.noun()} that is neither {ai} nor {bi}",
                   f"the {f.noun()} that is not {ai} and not {bi}", f"the {f.noun()} that doesn't {ab} or {bb}",
                   f"the {f.noun()} that is not {ai} or {bi}"))
    if f.r.random() < 0.2:  # one verb, two paths: "that moves neither in a line nor in a circle"
        a, b = f.pick((("linear", "circular"), ("circular", "linear")))
        pa, pb = (f.pick(_LIN_PATHS if m == "linear" else _CIRC_PATHS) for m in (a, b))
        body = f"the {f.noun()} that {f.pick(('moves', 'goes', 'travels'))} neither {pa} nor {pb}"
    text = f"Neither {a3} nor {b3}" if f.r.random() < 0.15 else f.request(body)
    return text, ALL - DENOTES[a] - DENOTES[b], True


def _or(f: _Frames):
    a, b = _two(f)
    body = f.pick((f"the {f.noun()} that {f.vp(a)[0]} or {f.vp(b)[0]}", f"the {f.pick(ADJECTIVES[a])} or the "
                   f"{f.pick(ADJECTIVES[b])} {f.pick(OBJECTS)}", f"either the {f.pick(ADJECTIVES[a])} one or the "
                   f"{f.pick(ADJECTIVES[b])} one", f"the {f.noun()} that is either {f.vp(a)[2]} or {f.vp(b)[2]}",
                   f"the {f.noun()} that {f.vp(a)[0]} or else {f.vp(b)[0]}"))
    return f.request(body), DENOTES[a] | DENOTES[b], True


def _keeps(f: _Frames):
    m = f.motion((3, 3, 0, 2, 0))
    stop = f.pick(("never stops", "doesn't stop", "does not stop", "keeps", "keeps on", "never ceases", "won't stop",
                   "is always", "is constantly", "goes on", "continues"))
    return f.request(f"the {f.noun()} that {stop} {f.vp(m)[2]}"), DENOTES[m], True


def _any(f: _Frames):
    m = f.motion((1, 1, 1, 4, 0)) if f.r.random() < 0.5 else None
    obj = f.pick(OBJECTS)
    if m is None:
        body = f.pick((f"a {obj}", f"any {obj}", f"one of the {obj}es", f"some {obj}", f"whichever {obj}", "whatever",
                       f"any of the {obj}es", "anything", "something", "one of them", f"either {obj}"))
        return f.request(body), ALL, True
    return f.request(f.pick((f"a {f.noun(m)}", f"any {obj} {f.positive(m)}", f"one of the {f.pick(ADJECTIVES[m])} "
                             f"{obj}es", f"a {obj} {f.positive(m)}", f"whatever {f.positive(m)}",
                             f"whichever {obj} {f.positive(m)}"))), DENOTES[m], True


def _property(f: _Frames):
    prop = f.pick(PROPERTIES)
    shape = f.pick(("a star", "a ball", "a heart", "a cylinder", "a pyramid", "a letter", "an egg"))
    body = f.pick((f"the {prop} {f.pick(OBJECTS)}", f"the {prop} {f.pick(OBJECTS)} {f.positive(f.motion())}",
                   f"the {prop} one", f"the one shaped like {shape}", f"the {f.pick(OBJECTS)} with a {prop} sticker",
                   f"the {f.pick(OBJECTS)} that is {prop}", f"the {f.pick(OBJECTS)} that looks {prop}"))
    return f.request(body), NOTHING, True


def _unrelated(f: _Frames):
    text = f.pick(UNRELATED)
    lead = f.pick(("", "", "Please ", "Could you ", "Now, "))
    text = lead + (text[0].lower() + text[1:] if lead else text)
    return text + f.pick(("", ".", "?", "!")), NOTHING, False


def _phrase(f: _Frames):
    m = f.motion((3, 3, 3, 1, 1))
    third, _, ing = f.vp(m)
    return f.pick((f"That {third}", ing[0].upper() + ing[1:], f"The one that {third}", f"The {f.pick(ADJECTIVES[m])} one")), \
        DENOTES[m], True


def _clause_first(f: _Frames):
    m = f.motion()
    lead = f"The {f.noun()} {f.positive(m)}"
    return f"{lead}{f.pick((', ', ': ', ' - '))}{f.pick(('grab it', 'pick it up', 'take it', 'get it', 'that one'))}" \
           f"{f.pick(('', '.', ' please.'))}", DENOTES[m], True


FRAMES = {"plain": (_plain, 28), "whose": (_whose, 3), "negation": (_negation, 14), "head-negation": (_head_negation, 14),
          "not-the": (_not_the, 5), "neither": (_neither, 7), "or": (_or, 6), "keeps": (_keeps, 4), "any": (_any, 6),
          "property": (_property, 6), "unrelated": (_unrelated, 6), "phrase": (_phrase, 5), "clause-first": (_clause_first, 5)}
"""Frame name -> (generator, share of the sentences in per cent)."""


def compose(n: int = 6000, seed: int = 0, exclude: Iterable[str] = (), banned_words: Iterable[str] = (),
            normalise=lambda t: " ".join(t.lower().split())) -> list[tuple[str, str, frozenset[str], bool]]:
    """``n`` rows ``(frame, text, boxes, asks)``, unique after ``normalise``; none of them equals a
    text of ``exclude`` or uses a word of ``banned_words`` (after ``normalise``)."""
    rng = random.Random(seed)
    f = _Frames(rng)
    taken = {normalise(t) for t in exclude}
    banned = set(banned_words)
    names = list(FRAMES)
    weights = [FRAMES[k][1] for k in names]
    out = []
    tries = 0
    while len(out) < n and tries < 50 * n:
        tries += 1
        frame = rng.choices(names, weights=weights)[0]
        text, boxes, asks = FRAMES[frame][0](f)
        key = normalise(text)
        if key in taken or banned & set(key.split()):
            continue
        taken.add(key)
        out.append((frame, text, boxes, asks))
    return out


HAND_PHRASES = {
    "high_five": ("a high five", "high five", "give me five", "gimme five", "slap my hand", "hit my palm", "up top",
                  "a hand slap", "slap five", "high-five me", "a five", "slap hands high", "raise your hand and slap mine",
                  "smack my palm", "palms up for a slap", "give me a high five", "let's high-five", "high five, buddy"),
    "toast_wine": ("a toast", "cheers", "raise your glass", "clink glasses", "let's toast", "here's to us", "bottoms up",
                   "to your health", "glasses up", "let's drink to that", "clink our cups", "a drink to celebrate",
                   "lift your glass", "a toast to friendship", "cheers, mate", "salute with a glass", "raise a glass",
                   "drink to our health", "let's raise our drinks"),
}
"""Phrases for each hand action, from a thesaurus's entries for a high five and a toast."""
_HAND_LEADS = ("", "", "Let's do ", "Give me ", "Time for ", "How about ", "Come on, ", "Please, ", "I want ", "Now, ",
               "Let's have ", "Can we do ")
_HAND_ENDS = ("", "", "!", ".", " now", " with me", ", friend", " please", " to celebrate", "!!")


def compose_hands(seed: int = 0, exclude: Iterable[str] = (), normalise=lambda t: " ".join(t.lower().split()),
                  per_action: int = 240) -> list[tuple[str, frozenset[str], bool]]:
    """Rows ``(text, actions, asks)``: each hand action's phrases in request frames, unique after
    ``normalise`` and none in ``exclude``."""
    rng = random.Random(seed)
    taken = {normalise(t) for t in exclude}
    out = []
    for action, phrases in HAND_PHRASES.items():
        n = 0
        for _ in range(50 * per_action):
            if n == per_action:
                break
            phrase = phrases[rng.randrange(len(phrases))]
            lead = _HAND_LEADS[rng.randrange(len(_HAND_LEADS))]
            text = lead + (phrase if lead else phrase[0].upper() + phrase[1:]) + _HAND_ENDS[rng.randrange(len(_HAND_ENDS))]
            if normalise(text) in taken:
                continue
            taken.add(normalise(text))
            out.append((text, frozenset({action}), True))
            n += 1
    rng.shuffle(out)
    return out
