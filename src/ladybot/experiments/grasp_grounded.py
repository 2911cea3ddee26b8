"""The grounded variant in the closed loop: canonical words, a negation, a refused sentence.

:func:`grounded_grasp_suite` runs the grounded run (the default ``ladybot train tabletop``) on the
canonical instruction of each box (Table 1's for linear and circular, ours for rest), one
negation and one sentence that names no box, at noise none (the paper's LB condition) and high
(sigma = 1 cm, the training noise), on the same unseen sequences as the paper's grasp suites
(:func:`ladybot.experiments.grasp.select_sequences`). A refused instruction makes no environment and
takes no physics step: the arm stays at home, and the table counts the refused sequences in
which a joint was commanded (``arm_moved``, 0 by construction, checked).
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

from ladybot.experiments.grasp import RowSettings, _config, _latency_summary, _pool, _run_rows, suite_setup
from ladybot.language.grounding import NONE, canonical_texts
from ladybot.language.instructions import Instruction
from ladybot.sim.controller import ControllerConfig

NEGATION_TEXT = "Take the moving box that does not go in a straight line"
"""The suite's negation (names the circular box); a validation sentence of ``grounding.tsv``."""
REFUSED_TEXT = "What is the weather like today"
"""The suite's sentence that names no box (a validation sentence of ``grounding.tsv``)."""
AMBIGUOUS_TEXT = "Take a moving box"
"""The suite's sentence that fits two boxes (both moving ones): to be asked about, not guessed."""
NOISES = ("none", "high")
"""Pose-noise levels of the suite: the paper's LB condition (none) and the networks' training
noise (high, sigma = 1 cm): the ``fitres`` network's fit-quality features are out of range on
noise-free windows, and the two rows tell that apart from a grounding fault."""


def grounded_instructions() -> list[Instruction]:
    """Canonical linear, circular and rest, the negation (circular), the refused sentence and
    the ambiguous one (asked)."""
    canon = canonical_texts()
    return [*(Instruction(c, canon[c], "canonical") for c in ("linear", "circular", "rest")),
            Instruction("circular", NEGATION_TEXT, "negation"), Instruction(NONE, REFUSED_TEXT, "refused"),
            Instruction(NONE, AMBIGUOUS_TEXT, "asked")]


def grounded_grasp_suite(
    run_dir: str | Path,
    data_dir: str | Path,
    *,
    sequences: int = 10,
    seed: int = 0,
    device: str = "cpu",
    progress: bool = True,
    config: ControllerConfig | None = None,
    instructions: Sequence[Instruction] | None = None,
    noises: Sequence[str] = NOISES,
    workers: int = 1,
) -> dict:
    """``sequences`` unseen sequences per instruction (default :func:`grounded_instructions`) and
    noise level, rolled out by ``workers`` processes (the same records). Returns ``{"rows",
    "episodes", "config"}``; each row adds ``arm_moved``: refused sequences in which the arm left
    home."""
    ccfg = config or ControllerConfig()
    lr, meta, _, _ = suite_setup(run_dir, data_dir, device)
    ins = list(instructions) if instructions is not None else grounded_instructions()
    env = pool = None  # one environment serves every episode (refused ones never make it)
    rows, episodes, lat = [], [], []
    try:
        pool = _pool(workers, lr, device, ccfg)
        for noise in noises:
            settings = RowSettings("model", noise, sequences, seed, ccfg, progress)
            r, e, env, la = _run_rows(lr, data_dir, ins, settings, env, pool)
            rows, episodes, lat = rows + r, episodes + e, lat + la
    finally:
        if env is not None:
            env.close()
        if pool is not None:
            pool.close()
    for r in rows:
        mine = [e for e in episodes if e["instruction_id"] == r["instruction_id"] and e["class"] == r["class"]
                and e["noise"] == r["noise"]]
        r["arm_moved"] = sum(1 for e in mine if e["outcome"] in ("refused", "asked") and e["max_joint_speed"] > 0)
    cfg = _config(lr, run_dir, data_dir, meta, seed, sequences, ccfg, device, workers)
    cfg.update(step_latency=_latency_summary(lat, episodes))
    return {"rows": rows, "episodes": episodes, "config": cfg}


def grounded_grasp_table(rows: Sequence[dict]) -> str:
    """Markdown: per instruction, success / wrong pick / fail pick / knocked / refused / asked
    rates, the successes over n with the Wilson 95 % interval, and the refused or asked sequences
    that moved the arm (for class none, success is refused or asked: the arm stayed home)."""
    lines = ["| instruction | class | noise | success | wrong pick | fail pick | knocked | refused | asked | "
             "successes (Wilson 95 %) | arm left home when refused or asked |",
             "|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        n = r["sequences"]
        lo, hi = r["success_ci"]
        k = round(r["success"] * n)
        refused = r["counts"]["refused"] + r["counts"].get("asked", 0)
        moved = "–" if not refused else f"{r.get('arm_moved')} of {refused}"
        lines.append(f"| {r['instruction']} ({r['instruction_id']}) | {r['class']} | {r['noise']} | "
                     f"{r['success']:.2f} | "
                     f"{r['wrong_pick']:.2f} | {r['fail_pick']:.2f} | {r['knocked']:.2f} | {r['refused']:.2f} | "
                     f"{r.get('asked', 0.0):.2f} | "
                     f"{k}/{n} ({lo:.2f}–{hi:.2f}) | "
                     f"{moved} |")
    return "\n".join(lines)


def pooled_rows(per_seed: Sequence[Sequence[dict]]) -> list[dict]:
    """Rows of several seeds' suites pooled per instruction: counts summed, rates and the Wilson
    interval recomputed (one seed: its rows as they are)."""
    from ladybot.stats import wilson_interval

    if len(per_seed) == 1:
        return list(per_seed[0])
    out: dict[tuple[str, str], dict] = {}
    for rows in per_seed:
        for r in rows:
            key = (r["class"], r["instruction_id"], r["noise"])
            if key not in out:
                out[key] = {**r, "counts": dict(r["counts"]), "sequences": 0, "arm_moved": 0}
                out[key]["counts"] = dict.fromkeys(r["counts"], 0)
            o = out[key]
            o["sequences"] += r["sequences"]
            o["arm_moved"] += r.get("arm_moved", 0)
            for k, v in r["counts"].items():
                o["counts"][k] += v
    for o in out.values():
        n, c = o["sequences"], o["counts"]
        good = c["refused"] + c.get("asked", 0) if o["class"] == NONE else c["success"]
        o.update(success=good / n, success_ci=list(wilson_interval(good, n)),
                 **{k: c.get(k, 0) / n for k in ("wrong_pick", "fail_pick", "knocked", "refused", "asked")})
    return list(out.values())
