from hypothesis import given
from hypothesis import strategies as st

from ladybot.language import typos
from ladybot.language.typos import correct_text, correct_word, osa_distance, vocabulary

VOCAB = vocabulary(["Pick the box moving in a straight line", "Take the circling box", "Grab the still box",
                    "The stationary block", "The box moving straight", "That circles"])


def test_osa_counts_a_swap_as_one_edit_and_stops_early():
    assert osa_distance("striaght", "straight") == 1
    assert osa_distance("cirlce", "circle") == 1
    assert osa_distance("kitten", "sitting", limit=3) == 3
    assert osa_distance("a", "abcdef", limit=2) == 3  # beyond the limit: limit + 1


@given(st.text("abcde", max_size=7), st.text("abcde", max_size=7))
def test_osa_is_symmetric_and_zero_only_for_equal_words(a, b):
    d = osa_distance(a, b, limit=20)
    assert d == osa_distance(b, a, limit=20) and (d == 0) == (a == b)


def test_unknown_words_are_read_as_the_nearest_training_word(monkeypatch):
    monkeypatch.setattr(typos, "REAL_WORD_ZIPF", None)  # the edit rule alone (the guard: below)
    assert correct_word("striaght", VOCAB) == "straight"
    assert correct_word("stationery", VOCAB) == "stationary"
    assert correct_word("stil", VOCAB) == "still" and correct_word("stil", VOCAB, min_len_1=5) is None  # 4 letters
    assert correct_word("straight", VOCAB) is None  # a training word stays
    assert correct_word("teh", VOCAB) is None  # short words are never changed
    assert correct_word("teleporting", VOCAB) is None  # nothing close: kept as it is
    text, made = correct_text("Pick up the box moving striaght", VOCAB)
    assert text == "Pick up the box moving straight" and made == [("striaght", "straight")]
    assert correct_text("Striaght box", VOCAB)[0] == "Straight box"  # the first letter's case is kept
    assert correct_word("cirlces", VOCAB) == "circles" and correct_word("cirlce", VOCAB) is None  # 6 letters: 1 edit


def test_without_a_vocabulary_nothing_changes():
    assert correct_text("Pick the box movng", {}) == ("Pick the box movng", [])


def test_a_real_english_word_is_never_corrected(monkeypatch):
    """The real-word guard: "swaying" is a real word (Zipf 3.1), not a typo of the training word "staying"."""
    vocab = vocabulary(["the box staying still", "go straight"])
    monkeypatch.setattr(typos, "REAL_WORD_ZIPF", None)
    assert correct_word("swaying", vocab) == "staying"  # what the edit rule alone does
    monkeypatch.setattr(typos, "REAL_WORD_ZIPF", 2.5)
    assert correct_word("swaying", vocab) is None
    assert correct_word("stayng", vocab) == "staying" and correct_word("straigth", vocab) == "straight"  # Zipf 0
    assert correct_text("Take the box that is swaying", vocab) == ("Take the box that is swaying", [])
    assert typos.zipf("swaying") > 2.5 > typos.zipf("stayng")
