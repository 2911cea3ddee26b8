"""Silence third-party progress bars and chatter (the encoder's "Loading weights" bars).

Set by the CLI before any work (workers inherit the environment) and again in each pipeline
worker, so a reproduction's output is the stage view only. Environment values the user set
win. ladybot's own bars pass ``disable=`` explicitly, which tqdm's environment defaults do not
override.
"""

from __future__ import annotations

import os
import sys

_ENV = {
    "TQDM_DISABLE": "1",  # tqdm >= 4.66 reads TQDM_* defaults from the environment
    "HF_HUB_DISABLE_PROGRESS_BARS": "1",  # transformers' bars follow huggingface_hub's switch
    "TRANSFORMERS_VERBOSITY": "error",
    "TRANSFORMERS_NO_ADVISORY_WARNINGS": "1",
    "TOKENIZERS_PARALLELISM": "false",
}


def quiet_third_party() -> None:
    """Environment switches for tqdm, huggingface_hub and transformers, and the live switch
    of an already imported transformers."""
    for k, v in _ENV.items():
        os.environ.setdefault(k, v)
    if "transformers" in sys.modules:
        from transformers.utils import logging as tlog

        tlog.disable_progress_bar()
        tlog.set_verbosity_error()
