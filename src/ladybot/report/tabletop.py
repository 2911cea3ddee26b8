"""Table-top tables: Tables 2 and 4, references and switch rates beside the paper's figures.

Every number here is read from evaluation results passed in; the paper's figures come from
:mod:`ladybot.report.paper` and only fill the reference rows.
"""

from __future__ import annotations

from ladybot.report import paper

VARIANT_TABLES = {"bag": ("Table 2", paper.TABLE2), "no-bag": ("Table 4", paper.TABLE4)}
VARIANT_TITLES = {
    "bag": "LaDyBot trained with the instruction bag",
    "no-bag": "LaDyBot trained without the instruction bag (canonical only)",
    "no-language": "no language (poses and look-ahead only)",
    "grounded": "grounded words (three boxes, canonical prototypes, refusal; the recommended variant)",
}


def _cell(s: float, e: float, s_sd: float | None = None, e_sd: float | None = None) -> str:
    if s_sd is None:
        return f"{s:.3f} / {e:.4f}"
    return f"{s:.3f}±{s_sd:.3f} / {e:.4f}±{e_sd:.4f}"


def _ours(r: dict) -> str:
    if r.get("pose_error_m") is None:  # refused: no pick, no pose
        return f"{r['success']:.3f} / refused"
    return _cell(r["success"], r["pose_error_m"], r.get("success_std"), r.get("pose_error_m_std"))


def tabletop_table(result: dict) -> str:
    """One variant's Table 2/4 layout: success / pose error (m), ours, paper and difference."""
    variant = result["config"]["variant"]
    name, ref = VARIANT_TABLES.get(variant, ("Ablation", None))
    rows = {(r["class"], r["instruction_id"]): r for r in result["rows"]}
    classes = list(dict.fromkeys(r["class"] for r in result["rows"]))
    cols = [c for c in paper.COLUMNS if any((k, c) in rows for k in classes)]
    head = ["", ""] + [("Canonical" if c == "canonical" else c.replace("NI", "NI ")) for c in cols]
    lines = [
        f"**{name}: {VARIANT_TITLES.get(variant, variant)}.** Object prediction success rate ↑ / "
        f"pose prediction error (m) ↓ on {result['config']['test_windows']} test windows, "
        f"pose noise σ = {result['config']['noise_sigma_m']} m"
        + (f"; mean ± std over {result['config']['n_seeds']} seeds." if result["config"].get("n_seeds", 1) > 1 else "."),
        "",
        "| " + " | ".join(head) + " |",
        "|" + "---|" * len(head),
    ]
    for c in classes:
        ours = [rows.get((c, col)) for col in cols]
        lines.append(f"| {c.capitalize()} | ours | " + " | ".join(
            _ours(r) if r else "–" for r in ours) + " |")
        if ref is not None:
            lines.append("| | paper | " + " | ".join(_cell(*ref[c][col]) for col in cols) + " |")
            lines.append("| | Δ | " + " | ".join(
                f"{r['success'] - ref[c][col][0]:+.3f} / {r['pose_error_m'] - ref[c][col][1]:+.4f}" if r else "–"
                for r, col in zip(ours, cols)) + " |")
    return "\n".join(lines)


def extra_rows_table(result: dict) -> str:
    """Rows whose instruction is not a paper column (a user's file)."""
    extra = [r for r in result["rows"] if r["instruction_id"] not in paper.COLUMNS]
    if not extra:
        return ""
    lines = ["| class | id | instruction | success ↑ | pose error (m) ↓ | n |", "|---|---|---|---|---|---|"]
    for r in extra:
        err = "refused" if r.get("pose_error_m") is None else f"{r['pose_error_m']:.4f}"
        lines.append(f"| {r['class']} | {r['instruction_id']} | {r['instruction']} | {r['success']:.3f} | {err} | {r['n']} |")
    return "\n".join(lines)


def reference_table(results: dict[str, dict]) -> str:
    """Constant-velocity and true-model-fit errors beside each variant's canonical error."""
    first = next(iter(results.values()))
    lines = [
        "| class | constant velocity (m) | true-model fit (m) | " + " | ".join(f"LaDyNet {v} (m)" for v in results) + " |",
        "|---|---|---|" + "---|" * len(results),
    ]
    for c, ref in first["reference"].items():
        ours = []
        for r in results.values():
            canon = [x for x in r["rows"] if x["instruction_id"] == "canonical" and x["class"] == c]
            ours.append(f"{canon[0]['pose_error_m']:.4f}" if canon and canon[0]["pose_error_m"] is not None else "–")
        lines.append(f"| {c} | {ref['constant_velocity_m']:.4f} | {ref['model_fit_m']:.4f} | " + " | ".join(ours) + " |")
    return "\n".join(lines)


def switch_table(results: dict[str, dict]) -> str:
    """Share of windows whose pick follows the words, per variant and instruction pair."""
    ids = list(dict.fromkeys(i for r in results.values() for i in r["switch_rate"]))
    lines = ["| variant | " + " | ".join(ids) + " |", "|---|" + "---|" * len(ids)]
    for v, r in results.items():
        lines.append(f"| {v} | " + " | ".join(f"{r['switch_rate'][i]:.3f}" if i in r["switch_rate"] else "–" for i in ids) + " |")
    return "\n".join(lines)


def tabletop_report(results: dict[str, dict], plots: dict[str, str] | None = None) -> str:
    """The table-top section: Tables 2 and 4 (and the ablation), references, switch rates."""
    first = next(iter(results.values()))["config"]
    parts = [
        "## Table-top: object selection and pose prediction",
        "",
        f"Data hash `{first['data_hash'][:12]}`, evaluation seed {first['eval_seed']}, "
        f"pose noise σ = {first['noise_sigma_m']} m.",
        "",
    ]
    for r in results.values():
        c = r["config"]
        enc = c["encoder"]["name"] if c["encoder"] else "none"
        parts += [tabletop_table(r), "", f"_Run `{c['run']}`: profile {c['profile']}, seed {c['seed']}, encoder {enc}._", ""]
        extra = extra_rows_table(r)
        if extra:
            parts += [extra, ""]
    parts += [
        "### Reference points (same test windows, the true target)",
        "",
        "Constant velocity: least-squares line through the 51 observed positions, extrapolated. "
        "True-model fit: knows the motion class; a line for linear boxes (so it equals constant "
        "velocity there), a circle with angular speed searched over ±[10, 11] rad/s for circular ones. "
        "These are references, not floors: with 1 cm noise on a 1 cm circle the fit is poorly conditioned.",
        "",
    ]
    parts += [reference_table(results), ""]
    parts += [
        "### Selection follows the words",
        "",
        "Share of test windows on which both classes' instructions of a pair pick their own box "
        "(a model that ignores the words picks the same box under both and scores 0 here).",
        "",
        switch_table(results),
        "",
    ]
    for name, path in (plots or {}).items():
        parts += [f"![{name}]({path})", ""]
    return "\n".join(parts)
