"""Markdown tables and plots: our measured figures beside the paper's.

Every number here is read from evaluation results passed in; the paper's figures come from
:mod:`ladybot.paper` and only fill the reference rows.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ladybot.report import paper

VARIANT_TABLES = {"bag": ("Table 2", paper.TABLE2), "no-bag": ("Table 4", paper.TABLE4)}
VARIANT_TITLES = {
    "bag": "LaDyBot trained with the instruction bag",
    "no-bag": "LaDyBot trained without the instruction bag (canonical only)",
    "no-language": "no language (poses and look-ahead only)",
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
            ours.append(f"{canon[0]['pose_error_m']:.4f}" if canon and canon[0]['pose_error_m'] is not None else "–")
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


def plot_predictions(samples: list[dict], path: str | Path) -> Path:
    """Predicted vs true future positions for a few test windows per class (top view).

    Each sample: ``observed (W+1, 3)`` of the named box, ``true (3,)``, ``pred (3,)``,
    ``cls``, ``lookahead_s``, ``correct`` (bool: the named box was picked).
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    classes = list(dict.fromkeys(s["cls"] for s in samples))
    per = max(sum(s["cls"] == c for s in samples) for c in classes)
    fig, axes = plt.subplots(len(classes), per, figsize=(2.6 * per, 2.6 * len(classes)), squeeze=False)
    for row, c in enumerate(classes):
        mine = [s for s in samples if s["cls"] == c]
        for col in range(per):
            ax = axes[row][col]
            if col >= len(mine):
                ax.axis("off")
                continue
            s = mine[col]
            o = np.asarray(s["observed"])
            ax.plot(o[:, 0], o[:, 1], ".", color="0.6", ms=3, label="observed window")
            ax.plot(*s["true"][:2], "o", color="tab:green", label="true future")
            ax.plot(*s["pred"][:2], "x", color="tab:red" if not s["correct"] else "tab:blue", ms=9,
                    mew=2, label="predicted")
            ax.set_title(f"{c}, L = {s['lookahead_s']:.2f} s", fontsize=8)
            ax.set_aspect("equal", adjustable="datalim")
            ax.tick_params(labelsize=6)
    axes[0][0].legend(fontsize=6, loc="best")
    fig.suptitle("Predicted (x) vs true (o) future position, top view (m); red x: wrong box picked", fontsize=9)
    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def aggregate(results: list[dict]) -> dict:
    """Mean (and std over seeds when there are several) of evaluation results of one variant."""
    if len(results) == 1:
        return results[0]
    first = results[0]
    out = {"rows": [], "switch_rate": {}, "reference": {}, "config": {**first["config"], "n_seeds": len(results),
                                                                     "seed": [r["config"]["seed"] for r in results]}}
    for i, row in enumerate(first["rows"]):
        vals = {k: np.array([r["rows"][i][k] for r in results]) for k in ("success", "pose_error_m")}
        out["rows"].append({**row, **{k: float(v.mean()) for k, v in vals.items()},
                            **{f"{k}_std": float(v.std(ddof=1)) for k, v in vals.items()}})
    for k in first["switch_rate"]:
        out["switch_rate"][k] = float(np.mean([r["switch_rate"][k] for r in results]))
    for c, ref in first["reference"].items():
        out["reference"][c] = {k: float(np.mean([r["reference"][c][k] for r in results])) for k in ref}
    return out


def aggregate_hands(results: list[dict]) -> dict:
    """Mean over seeds of each hand figure (``recognition``, ``pose_error_mm``), std over seeds."""
    if len(results) == 1:
        return results[0]

    def merge(items: list):
        first = items[0]
        if isinstance(first, dict):
            out = {k: merge([it[k] for it in items]) for k in first if not k.endswith("_std")}
            for k in ("recognition", "pose_error_mm"):
                if k in first and isinstance(first[k], (int, float)):
                    vals = np.array([it[k] for it in items], float)
                    out[k], out[f"{k}_std"] = float(vals.mean()), float(vals.std(ddof=1))
            return out
        if isinstance(first, list) and first and isinstance(first[0], dict) and len({len(i) for i in items}) == 1:
            return [merge(list(group)) for group in zip(*items)]
        return first

    merged = merge(results)
    merged["config"] = {**results[0]["config"], "seeds": [r["config"].get("seed") for r in results]}
    return merged


def markdown_to_html(md: str, base: Path, title: str = "LaDyBot report") -> str:
    """A small, self-contained HTML rendering of our report markdown (images embedded)."""
    import base64
    import html
    import re

    def inline(t: str) -> str:
        t = html.escape(t)
        t = re.sub(r"\*\*(.+?)\*\*", r"<b>\1</b>", t)
        t = re.sub(r"`(.+?)`", r"<code>\1</code>", t)
        return re.sub(r"(?<![\w*])_(.+?)_(?![\w*])", r"<i>\1</i>", t)

    body, table, para = [], [], []

    def flush() -> None:
        if para:
            body.append("<p>" + inline(" ".join(para)) + "</p>")
            para.clear()
        if table:
            rows = [r for r in table if not re.fullmatch(r"\|?(\s*:?-+:?\s*\|)+\s*", r)]
            cells = [[c.strip() for c in r.strip().strip("|").split("|")] for r in rows]
            h = "".join(f"<th>{inline(c)}</th>" for c in cells[0])
            b = "".join("<tr>" + "".join(f"<td>{inline(c)}</td>" for c in r) + "</tr>" for r in cells[1:])
            body.append(f"<table><thead><tr>{h}</tr></thead><tbody>{b}</tbody></table>")
            table.clear()

    for line in md.splitlines():
        img = re.fullmatch(r"!\[(.*?)\]\((.+?)\)", line.strip())
        if line.startswith("|"):
            if para:
                flush()
            table.append(line)
            continue
        flush()
        if img:
            p = base / img.group(2)
            if p.is_file():
                data = base64.b64encode(p.read_bytes()).decode()
                body.append(f'<figure><img alt="{html.escape(img.group(1))}" src="data:image/png;base64,{data}">'
                            f"<figcaption>{inline(img.group(1))}</figcaption></figure>")
        elif line.startswith("#"):
            level = len(line) - len(line.lstrip("#"))
            body.append(f"<h{level}>{inline(line.lstrip('#').strip())}</h{level}>")
        elif line.startswith("- "):
            body.append(f"<ul><li>{inline(line[2:])}</li></ul>")
        elif line.strip():
            para.append(line.strip())
    flush()
    style = ("body{font-family:sans-serif;max-width:1200px;margin:2em auto;line-height:1.4}"
             "table{border-collapse:collapse;margin:1em 0;font-size:90%}td,th{border:1px solid #bbb;padding:3px 8px}"
             "th{background:#eee}img{max-width:100%}code{background:#f4f4f4}")
    return (f"<!doctype html><html><head><meta charset='utf-8'><title>{html.escape(title)}</title>"
            f"<style>{style}</style></head><body>{''.join(body)}</body></html>\n")


def environment_section(cfg, outcomes: dict) -> str:
    """Versions, device, encoder, profile, seeds and wall time per stage."""
    import os
    import platform

    import torch

    from ladybot import __version__

    lines = [
        "## Environment",
        "",
        f"- ladybot {__version__}, Python {platform.python_version()}, torch {torch.__version__}, "
        f"numpy {np.__version__}, {platform.machine()}, {os.cpu_count()} cores; every job runs torch with 1 thread",
        f"- profile `{cfg.profile}`, seeds {list(range(cfg.seeds))}, encoder `{cfg.encoder}`, device `{cfg.device}`",
        "",
        "| stage | status | wall time (s) |",
        "|---|---|---|",
    ]
    for name, oc in outcomes.items():
        wall = (oc.manifest or {}).get("wall_s")
        status = oc.status if oc.status != "failed" else f"FAILED: {oc.error}"
        lines.append(f"| {name} | {status} | {wall:.1f} |" if wall is not None else f"| {name} | {status} | – |")
    return "\n".join(lines)


def write_full_report(out: Path, cfg, outcomes: dict) -> str:
    """``report.md`` and ``report.html`` from the stages' manifests; returns the markdown."""
    from ladybot.io import write_text

    def results(prefix: str) -> list[dict]:
        return [oc.manifest["result"] for n, oc in outcomes.items() if n.startswith(prefix) and oc.manifest]

    parts = ["# LaDyBot report", "",
             f"Profile `{cfg.profile}`, {cfg.seeds} seed(s), encoder `{cfg.encoder}`. Every number below was "
             "read from the stages' outputs in this folder; the paper's figures are the reference rows.", ""]
    failed = [(n, oc.error) for n, oc in outcomes.items() if oc.status == "failed"]
    if failed:
        parts += ["## Failed stages", ""] + [f"- `{n}`: {e}" for n, e in failed] + [""]
    if "tabletop" in cfg.only:
        from ladybot.training.loop import VARIANTS

        tab = {v: aggregate(r) for v in VARIANTS if (r := results(f"eval-tabletop-{v}-"))}
        if tab:
            plots = {}
            for n, oc in outcomes.items():
                if n.startswith("eval-tabletop-bag-") and oc.manifest and oc.manifest["result"].get("plot"):
                    plots["Predicted vs true future positions (bag model)"] = oc.manifest["result"]["plot"]
                    break
            parts += [tabletop_report(tab, plots), ""]
    if "grasp" in cfg.only:
        from ladybot.experiments.grasp import grasp_tables

        bag, nobag = results("grasp-bag-"), results("grasp-no-bag-")
        if bag or nobag:
            parts += ["## Closed loop: grasping moving boxes in PyBullet", ""]
            if cfg.seeds > 1:
                parts += [f"Rates pooled over {cfg.seeds} seeds (each seed: its own data, model and noise draws).", ""]
            parts += [grasp_tables([r for x in bag for r in x["rows"]] or None,
                                   [r for x in nobag for r in x["rows"]] or None), ""]
            lat = [x["config"]["step_latency"] for x in bag + nobag if "median_ms" in x["config"].get("step_latency", {})]
            if lat:
                parts += [f"Control step (window + LaDyNet + controller + IK), model mode: median "
                          f"{lat[0]['median_ms']:.2f} ms, p99 {lat[0]['p99_ms']:.2f} ms (240 Hz leaves 4.17 ms).", ""]
            fig = next((x.get("figure") for x in bag if x.get("figure")), None)
            if fig:
                parts += [f"![Figure 3: a grasp sequence, predicted future positions and selection confidence]({fig})", ""]
    if "hands" in cfg.only:
        from ladybot.tasks.hands import hands_report
        from ladybot.training.loop import VARIANTS

        hands = {v: aggregate_hands(r) for v in VARIANTS if (r := results(f"eval-hands-{v}-"))}
        if hands:
            if cfg.seeds > 1:
                parts += [f"Hand figures: mean over {cfg.seeds} seeds of the fold means; ± is the std over seeds.", ""]
            fig = next((oc.manifest["result"].get("figure") for n, oc in outcomes.items()
                        if n.startswith("eval-hands-bag-") and oc.manifest), None)
            parts += [hands_report(hands, figure=fig), ""]
    for section in EXTRA_SECTIONS:
        text = section(out, cfg, outcomes)
        if text:
            parts += [text, ""]
    parts += [environment_section(cfg, outcomes), ""]
    md = "\n".join(parts)
    write_text(out / "report.md", md)
    write_text(out / "report.html", markdown_to_html(md, out))
    return md


EXTRA_SECTIONS: list = []  # (out, cfg, outcomes) -> markdown; grasp and hand sections register here
