"""The grounding training rows shipped as package data are what their generators write today.

Regenerating each (``python -m ladybot.language.training_rows.<name>``) gives the committed text
byte for byte; if a change of the sentence sets or of a generator changes it, regenerate the file
and say so in the commit.
"""

from __future__ import annotations

import subprocess
import sys
from importlib import resources

import pytest

from ladybot.language.training_rows import frames, shapes, trigrams, vocab


def _package_text(name: str) -> str:
    return resources.files("ladybot").joinpath(f"language/{name}").read_text("utf-8")


@pytest.mark.parametrize("module, name", [(vocab, "grounding_vocab.tsv"), (frames, "grounding_frames.tsv")])
def test_regenerating_a_review_file_gives_the_committed_file(module, name):
    assert module.render() == _package_text(name)


def test_regenerating_the_shape_rows_gives_the_committed_section_of_grounding_tsv():
    section = "".join(line + "\n" for line in shapes.committed_rows())
    assert section.count("\n") > 40
    assert shapes.render() == section
    assert section in _package_text("grounding.tsv")


def test_the_generator_runs_as_a_module_and_prints_the_file():
    out = subprocess.run([sys.executable, "-m", "ladybot.language.training_rows.frames"], capture_output=True,
                         timeout=300, check=True).stdout
    assert out.decode("utf-8") == _package_text("grounding_frames.tsv")


def test_trigrams_are_of_normalised_words():
    assert trigrams("Pick the  Round, box now") == {("pick", "the", "round"), ("the", "round", "box"),
                                                   ("round", "box", "now")}
    assert trigrams("two words") == set()
