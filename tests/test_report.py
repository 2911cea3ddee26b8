import numpy as np

from ladybot.report import paper
from ladybot.report.aggregate import aggregate, aggregate_hands
from ladybot.report.html import markdown_to_html
from ladybot.report.tabletop import tabletop_table


def _result(seed: int, success: float, variant: str = "bag") -> dict:
    rows = [{"class": c, "instruction_id": i, "instruction": f"{c} {i}", "success": success, "pose_error_m": 0.02 + seed * 0.01,
             "n": 100} for c in ("linear", "circular") for i in paper.COLUMNS]
    return {"rows": rows, "switch_rate": {"canonical": success}, "reference": {"linear": {"constant_velocity_m": 0.1,
            "model_fit_m": 0.1}}, "config": {"variant": variant, "test_windows": 100, "noise_sigma_m": 0.01, "seed": seed}}


def test_table_shows_ours_the_papers_and_the_difference():
    md = tabletop_table(_result(0, 0.9))
    assert "Table 2" in md and "0.900 / 0.0200" in md
    assert "0.958 / 0.0429" in md  # the paper's linear canonical cell
    assert "-0.058 / -0.0229" in md  # ours minus the paper's
    assert "Table 4" in tabletop_table(_result(0, 0.9, "no-bag"))


def test_seed_aggregate_is_mean_with_std():
    agg = aggregate([_result(0, 0.8), _result(1, 1.0)])
    row = agg["rows"][0]
    assert row["success"] == 0.9 and np.isclose(row["success_std"], np.std([0.8, 1.0], ddof=1))
    assert np.isclose(row["pose_error_m"], 0.025) and agg["config"]["n_seeds"] == 2
    assert "0.900±0.141" in tabletop_table(agg) and "mean ± std over 2 seeds" in tabletop_table(agg)


def test_hand_aggregate_over_seeds():
    a = {"table7": {"canonical": {"recognition": 1.0, "recognition_std": 0.0, "pose_error_mm": 30.0,
                                  "pose_error_mm_std": 1.0}}, "config": {"seed": 0}}
    b = {"table7": {"canonical": {"recognition": 0.8, "recognition_std": 0.0, "pose_error_mm": 34.0,
                                  "pose_error_mm_std": 1.0}}, "config": {"seed": 1}}
    cell = aggregate_hands([a, b])["table7"]["canonical"]
    assert np.isclose(cell["recognition"], 0.9) and np.isclose(cell["pose_error_mm_std"], np.std([30, 34], ddof=1))


def test_html_is_self_contained(tmp_path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    plt.plot([0, 1])
    plt.savefig(tmp_path / "p.png")
    html = markdown_to_html("# T\n\n| a | b |\n|---|---|\n| 1 | **2** |\n\n![cap](p.png)\n", tmp_path)
    assert "<table>" in html and "<b>2</b>" in html and "data:image/png;base64," in html and "p.png\"" not in html
