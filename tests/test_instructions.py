import pytest

from ladybot.errors import LadybotError
from ladybot.language.instructions import load_bags, read_bag_file, read_instruction_file


def test_tabletop_bags_match_table1():
    b = load_bags("tabletop")
    assert b.classes == ("linear", "circular")
    assert b.canonical["linear"] == "Pick the objects that are pushed linearly"
    assert b.canonical["circular"] == "Pick the objects that are spinning circularly"
    assert all(len(b.train[c]) == 10 and b.train[c][0] == b.canonical[c] for c in b.classes)
    assert b.test["circular"][2] == "Select objects that are pushed in a circular motion"
    assert b.test["linear"][0] == "Identify objects that are proceeding directly forward"
    ids = [(i.cls, i.id) for i in b.evaluation_set()]
    assert ids[:5] == [("linear", "canonical"), ("linear", "NI1"), ("linear", "NI2"), ("linear", "NI3"), ("linear", "NI4")]
    assert not set(b.train["linear"]) & set(b.test["linear"])


def test_hand_bags_match_table6_with_row6_canonical():
    b = load_bags("hands")
    assert b.canonical == {"high_five": "Slap me a high five", "toast_wine": "Raise our glasses in celebration"}
    assert all(len(b.train[c]) == 7 and len(b.test[c]) == 3 for c in b.classes)
    assert b.train["toast_wine"][0] == "Raise our glasses in celebration"
    assert "Let's clink our glasses" in b.train["toast_wine"]


def test_user_instruction_file(tmp_path):
    f = tmp_path / "ins.tsv"
    f.write_text("# my instructions\nlinear\tTake the  box going straight\n\ncircular\tGet the spinner\n")
    ins = read_instruction_file(f, ("linear", "circular"))
    assert [(i.cls, i.text, i.id) for i in ins] == [
        ("linear", "Take the box going straight", "file:2"), ("circular", "Get the spinner", "file:4")]
    bag = read_bag_file(f, load_bags("tabletop"))
    assert bag.canonical["linear"] == "Take the box going straight" and bag.train["circular"] == ("Get the spinner",)


@pytest.mark.parametrize("content,msg", [
    ("diagonal\tgo\n", "unknown class"),
    ("linear go straight\n", "class<TAB>text"),
    ("linear\t   \n", "empty instruction"),
    ("# nothing\n", "no instructions"),
])
def test_bad_instruction_files(tmp_path, content, msg):
    f = tmp_path / "bad.tsv"
    f.write_text(content)
    with pytest.raises(LadybotError, match=msg):
        read_instruction_file(f, ("linear", "circular"))


def test_missing_file_and_unknown_task(tmp_path):
    with pytest.raises(LadybotError, match="not found"):
        read_instruction_file(tmp_path / "nope.tsv", ("linear",))
    with pytest.raises(LadybotError, match="no instructions for task"):
        load_bags("juggling")
