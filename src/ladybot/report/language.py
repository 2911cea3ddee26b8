"""The language table: per class and sentence set, selection and refusal, variant beside variant.

Read from the ``language`` part of the table-top evaluation stages (``tasks.grounded.
evaluate_language``): Table 1's NI sentences per class, our held-out test sentences per class
(linear, circular, rest, none), their negations, and all valid ones. For a ``none`` group the
selection column is the share refused (refusing is right); for the others a refusal is a miss.
"""

from __future__ import annotations

import numpy as np

GROUPS = ("paper NI linear", "paper NI circular", "test linear", "test circular", "test rest", "test negation",
          "test none", "test valid (all)")
ORDER = ("bag", "no-bag", "grounded")
AUGMENTATION_NOTE = (
    "Augmentation: only `bag` is augmented: with probability `text_mix` a data point's instruction "
    "embedding is a random convex mix (Dirichlet(1)) of its class's bag embeddings, then N(0, `text_noise`) "
    "noise per dimension is added and the vector re-normalised (the run's `config.json` records both). "
    "`no-bag`, `no-language` and `grounded` see unaugmented embeddings (their configs carry no augmentation "
    "fields); `grounded` sees only each class's canonical embedding, whatever words the user gives, after "
    "the learned grounder has mapped the words to a class, asked which one, or refused them."
)


def language_table(summaries: dict[str, dict]) -> str:
    """``summaries[variant][group] = {"selection", "refused", "min_selection", "sentences"}``."""
    vs = [v for v in ORDER if v in summaries] + [v for v in summaries if v not in ORDER]
    head = "| sentences | n | " + " | ".join(f"{v} sel. | {v} refused" for v in vs) + " |"
    lines = [head, "|---|---|" + "---|---|" * len(vs)]
    for g in GROUPS:
        cells, n = [], None
        for v in vs:
            s = summaries[v].get(g)
            if s is None:
                cells.append("– | –")
                continue
            n = s["sentences"]
            cells.append(f"{s['selection']:.3f} (min {s['min_selection']:.2f}) | {s['refused']:.3f}")
        if n is not None:
            lines.append(f"| {g} | {n} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def _mean_summary(items: list[dict]) -> dict:
    out = {}
    for g in items[0]:
        out[g] = {k: float(np.mean([it[g][k] for it in items])) for k in ("selection", "refused")}
        out[g]["min_selection"] = float(np.min([it[g]["min_selection"] for it in items]))
        out[g]["sentences"] = items[0][g]["sentences"]
    return out


def coverage_table(cov: dict) -> str:
    """Markdown: empirical coverage of the calibrated set against 1 - epsilon, and per sentence
    group the shares acted on, asked about and refused (the grounder's own test figures)."""
    lines = ["| epsilon | target 1 - eps | covered / n | coverage | Wilson 95 % | target inside |", "|---|---|---|---|---|---|"]
    for r in cov["coverage"]:
        lo, hi = r["ci"]
        lines.append(f"| {r['epsilon']:g} | {r['target']:.2f} | {r['covered']}/{r['n']} | {r['coverage']:.3f} | "
                     f"{lo:.3f}–{hi:.3f} | {'yes' if lo <= r['target'] <= hi else 'no'} |")
    lines += ["", f"| test sentences (epsilon {cov['epsilon']:g}) | n | acted | asked | refused |", "|---|---|---|---|---|"]
    for group, d in cov["outcomes"].items():
        n = d["n"]
        lines.append(f"| {group} | {n} | {d['act'] / n:.3f} | {d['ask'] / n:.3f} | {d['refuse'] / n:.3f} |")
    return "\n".join(lines)


def plot_coverage(cov: dict, path) -> None:
    """Coverage against 1 - epsilon with Wilson intervals (the diagonal is the guarantee)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from ladybot.io import write_figure

    t = np.array([r["target"] for r in cov["coverage"]])
    c = np.array([r["coverage"] for r in cov["coverage"]])
    ci = np.array([r["ci"] for r in cov["coverage"]])
    fig, ax = plt.subplots(figsize=(4, 4))
    ax.plot([0.85, 1.0], [0.85, 1.0], "--", color="0.5", label="1 - epsilon")
    ax.errorbar(t, c, yerr=[c - ci[:, 0], ci[:, 1] - c], fmt="o", capsize=3, label="test coverage (Wilson 95 %)")
    ax.set_xlabel("1 - epsilon")
    ax.set_ylabel("share of test sentences whose box is in the set")
    ax.legend(fontsize=8)
    fig.tight_layout()
    write_figure(path, fig, dpi=110)
    plt.close(fig)


def coverage_section(out, by: dict) -> str:
    """The grounded variant's calibration on the test sentences (empty without one)."""
    cov = next((c for c in by.get("grounded", []) if c), None)
    if cov is None:
        return ""
    plot_coverage(cov, out / "grounder_coverage.png")
    return "\n".join(["### Grounder: calibrated sets on the blind test sentences", "",
                      "The grounded variant acts when its calibrated set holds one box, asks which box is meant "
                      "when it holds two or three, and refuses when it holds none. Split-conformal calibration "
                      "promises that the meant box is in the set with probability at least 1 - epsilon.", "",
                      coverage_table(cov), "", "![coverage](grounder_coverage.png)"])


def language_section(out, cfg, outcomes: dict) -> str:
    """The report's language section from the table-top evaluation stages (empty without them)."""
    by: dict[str, list[dict]] = {}
    cov: dict[str, list[dict]] = {}
    for oc in outcomes.values():
        m = oc.manifest
        if not m or not m.get("function", "").endswith(":evaluate") or m["config"].get("task") != "tabletop":
            continue
        lang = m["result"].get("language")
        if lang:
            by.setdefault(m["config"].get("variant"), []).append(lang["summary"])
            cov.setdefault(m["config"].get("variant"), []).append(lang.get("coverage"))
    if not by:
        return ""
    from pathlib import Path

    calibration = coverage_section(Path(out), cov)
    return "\n".join([
        "### Language: which box the words name, and what is refused",
        "",
        "Per sentence group: mean selection success over the sentences (its minimum in brackets) and the "
        "share of sentences refused, on the fixed test windows. Our test sentences (the test set of `grounding.tsv`, "
        "written blind) were written before any measurement with them and never used to tune; `none` rows "
        "count a refusal as "
        "success. The paper's variants cannot name the box at rest nor refuse.",
        "",
        language_table({v: _mean_summary(s) for v, s in by.items()}),
        "",
        AUGMENTATION_NOTE,
        *(["", calibration] if calibration else []),
    ])
