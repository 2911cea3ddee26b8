"""A committed run (``tests/fixtures/run-v2``, the on-disk format of runs) still loads and
predicts the same.

If this fails, the on-disk format of a run changed: existing runs in users' folders would stop
loading. Keep loading them, or regenerate the fixture with ``tests/fixtures/make_fixture_run.py``
in a commit that says the format changed on purpose.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np

from ladybot.predictors.network import open_run

FIXTURES = Path(__file__).parent / "fixtures"
sys.path.insert(0, str(FIXTURES))

from make_fixture_run import fixture_window  # noqa: E402


def test_committed_run_loads_and_predicts_as_recorded(fake_encoder):
    run = FIXTURES / "run-v2"
    lr = open_run(run, "tabletop", "cpu", encoder=fake_encoder)
    assert lr.classes == ("linear", "circular") and lr.spec.window == 50
    expected = json.loads((run / "expected.json").read_text())
    got = lr.predict_one(fixture_window(), 0.3, expected["instruction"])
    assert got["choice"] == expected["choice"]
    np.testing.assert_allclose(got["scores"], expected["scores"], rtol=1e-6, atol=1e-7)
    np.testing.assert_allclose(got["position"], expected["position"], rtol=1e-6, atol=1e-7)
