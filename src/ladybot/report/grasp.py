"""Tables 3 and 5: the grasp experiments' rows (:mod:`ladybot.experiments.grasp`) beside the paper's figures."""

from __future__ import annotations

from collections.abc import Sequence

from ladybot.data.episodes import TARGET_CLASSES
from ladybot.experiments.grasp import GRASP_NI
from ladybot.report.paper import GRASP_COLUMNS, TABLE3, TABLE5


def grasp_column(row: dict) -> str | None:
    """Paper column id of a row: ``gt``, ``none``/``low``/``high`` (canonical), ``NI1..4``."""
    if row["mode"] == "gt":
        return "gt"
    if row["instruction_id"] == "canonical" and row["noise"] in ("none", "low", "high"):
        return row["noise"]
    if row["instruction_id"] in GRASP_NI and row["noise"] == "none":
        return row["instruction_id"]
    return None


_HEADERS = {"gt": "GT poses", "none": "LB", "low": "LB + low noise", "high": "LB + high noise",
            "NI1": "LB + NI 1", "NI2": "LB + NI 2", "NI3": "LB + NI 3", "NI4": "LB + NI 4"}


def _one_table(title: str, rows: Sequence[dict], paper: dict, columns: Sequence[str]) -> str:
    cells: dict[tuple[str, str], dict] = {}
    for r in rows:
        col = grasp_column(r)
        if col in columns:
            cells[(r["class"], col)] = r
    lines = [f"**{title}** — success / wrong pick / fail pick per sequence (fail includes the target knocked "
             "off its path); ours with (successes/n; Wilson 95 % interval of the success rate).", "",
             "| | " + " | ".join(_HEADERS[c] for c in columns) + " |",
             "|---|" + "---|" * len(columns)]
    for cls in TARGET_CLASSES:
        ours = []
        for c in columns:
            r = cells.get((cls, c))
            if r is None:
                ours.append("—")
                continue
            k = round(r["success"] * r["sequences"])
            lo, hi = r["success_ci"]
            knocked = r.get("knocked", 0.0)  # a fail pick by contact: counted in the fail column
            kn = f"; {round(knocked * r['sequences'])} knocked" if knocked else ""
            ours.append(f"{r['success']:.2f} / {r['wrong_pick']:.2f} / {r['fail_pick'] + knocked:.2f} "
                        f"({k}/{r['sequences']}; {lo:.2f}–{hi:.2f}{kn})")
        lines.append(f"| {cls} (ours) | " + " | ".join(ours) + " |")
        ref = [" / ".join(f"{v:.1f}" for v in paper[cls][c]) if c in paper[cls] else "—" for c in columns]
        lines.append(f"| {cls} (paper) | " + " | ".join(ref) + " |")
    return "\n".join(lines)


def grasp_tables(bag_rows: Sequence[dict] | None, nobag_rows: Sequence[dict] | None) -> str:
    """Markdown Tables 3 (bag model, with GT poses) and 5 (no-bag model), ours beside the paper's."""
    parts = ["### Grasping moving boxes (Tables 3 and 5)", ""]
    n = sorted({r["sequences"] for r in (*(bag_rows or ()), *(nobag_rows or ()))})
    nn = "/".join(map(str, n)) if n else "10"
    parts += [f"Each cell is over {nn} unseen sequences per class. With so few sequences the rates are coarse "
              f"and their 95 % (Wilson) intervals are wide: 10/10 is still compatible with a true rate of 0.72, "
              f"9/10 with 0.60, so differences of one or two sequences between us and the paper are not "
              f"significant.", ""]
    if bag_rows is not None:
        parts += [_one_table("Table 3 (model trained with the instruction bag)", bag_rows, TABLE3, GRASP_COLUMNS), ""]
    if nobag_rows is not None:
        cols = [c for c in GRASP_COLUMNS if c != "gt"]
        parts += [_one_table("Table 5 (model trained without the bag, canonical instructions only)", nobag_rows,
                             TABLE5, cols), ""]
    return "\n".join(parts).rstrip() + "\n"
