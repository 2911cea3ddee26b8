"""Grasping with filters: LaDyNet picks the box, a filter predicts where it will be.

:func:`filter_grasp_suite` runs the paper's LB columns (canonical instructions, noise
none/low/high) once per filter, on the same sequences and noise draws as
:func:`ladybot.experiments.grasp.grasp_suite`, so its rows sit beside LaDyNet's. The filters'
parameters are fitted on the training split at each noise level
(:func:`ladybot.predictors.tabletop_filters.fit_on_training`); the language-primed IMM's mode
prior comes from the instruction's grounded class (:func:`~ladybot.predictors.tabletop_filters.ground_class`).
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

from ladybot.data.episodes import TARGET_CLASSES
from ladybot.errors import LadybotError
from ladybot.experiments.grasp import RowSettings, _config, _latency_summary, _run_rows, suite_setup
from ladybot.predictors.filters import FILTERS
from ladybot.predictors.ladynet import LaDyNetPredictor
from ladybot.predictors.tabletop_filters import FilterPredictor, fit_on_training, ground_class
from ladybot.sim.controller import ControllerConfig

GRASP_FILTERS = ("imm", "imm_language")
"""Filters of the default suite (the CV Kalman filter can be asked for)."""
FILTER_NAMES = {"ladynet": "LaDyNet", "kalman_cv": "CV Kalman", "imm": "IMM CV+CT", "imm_language": "language-primed IMM"}


def filter_grasp_suite(
    run_dir: str | Path,
    data_dir: str | Path,
    *,
    filters: Sequence[str] = GRASP_FILTERS,
    noises: Sequence[str] = ("none", "low", "high"),
    sequences: int = 10,
    seed: int = 0,
    device: str = "cpu",
    progress: bool = True,
    config: ControllerConfig | None = None,
) -> dict:
    """Rows ``{"predictor": name, ...}`` of the LB columns for each filter, like ``grasp_suite``'s."""
    bad = [f for f in filters if f not in FILTERS]
    if bad:
        raise LadybotError(f"unknown filter(s) {', '.join(bad)} (choose from {', '.join(FILTERS)})")
    ccfg = config or ControllerConfig()
    lr, meta, bags, canonical = suite_setup(run_dir, data_dir, device)
    encoder = lr.encoder
    if encoder is None:
        from ladybot.language.encoders import make_encoder

        encoder = make_encoder("minilm")
    grounded = {i.text: ground_class(encoder, i.text, bags) for i in canonical}
    rows, episodes, lat, fits = [], [], [], {}
    env = None
    try:
        for name in filters:
            for noise in noises:
                def make(run, ins, sigma, name=name):
                    params, record = fit_on_training(data_dir, run.spec, sigma)
                    fits[f"{sigma:g}"] = {"params": params.to_dict(), "fit": record}
                    return FilterPredictor(LaDyNetPredictor(run, ins), name, params, grounded[ins.text])

                settings = RowSettings("model", noise, sequences, seed, ccfg, progress, make_predictor=make)
                r, e, env, la = _run_rows(lr, data_dir, canonical, settings, env)
                rows += [{**x, "predictor": name} for x in r]
                episodes += [{**x, "predictor": name} for x in e]
                lat += la
    finally:
        if env is not None:
            env.close()
    cfg = _config(lr, run_dir, data_dir, meta, seed, sequences, ccfg, device)
    cfg.update(filters=list(filters), grounded=grounded, filter_fits=fits, step_latency=_latency_summary(lat),
               selection="LaDyNet scores of the run; position: the filter on the chosen box")
    return {"rows": rows, "episodes": episodes, "config": cfg}


def filter_grasp_table(ladynet_rows: Sequence[dict] | None, filter_rows: Sequence[dict]) -> str:
    """Markdown: success / wrong / fail per class and noise level, LaDyNet's rows and each filter's."""
    noises = ("none", "low", "high")
    by: dict[tuple[str, str, str], dict] = {}
    for r in (*(ladynet_rows or ()), *filter_rows):
        if r["mode"] == "model" and r["instruction_id"] == "canonical":
            by[(r.get("predictor", "ladynet"), r["class"], r["noise"])] = r
    preds = list(dict.fromkeys(k[0] for k in by))
    lines = ["**Grasping with filters** — LaDyNet selects the box in every row; the position comes from LaDyNet "
             "or from a filter tracking the chosen box. Success / wrong pick / fail pick per sequence "
             "(successes/n), canonical instructions.", "",
             "| class | position from | " + " | ".join(f"noise {n}" for n in noises) + " |",
             "|---|---|" + "---|" * len(noises)]
    for cls in TARGET_CLASSES:
        for p in preds:
            cells = []
            for n in noises:
                r = by.get((p, cls, n))
                if r is None:
                    cells.append("—")
                    continue
                k = round(r["success"] * r["sequences"])
                cells.append(f"{r['success']:.2f} / {r['wrong_pick']:.2f} / {r['fail_pick']:.2f} ({k}/{r['sequences']})")
            lines.append(f"| {cls} | {FILTER_NAMES.get(p, p)} | " + " | ".join(cells) + " |")
    return "\n".join(lines)
