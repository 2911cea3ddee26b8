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


def test_the_grasp_section_shows_the_grounded_closed_loop_alone_or_beside_the_paper_tables():
    from types import SimpleNamespace

    from ladybot.pipeline.report import grasp_section

    row = {"class": "none", "instruction_id": "refused", "noise": "none", "instruction": "What is the weather like today",
           "sequences": 10, "success": 1.0, "success_ci": [0.72, 1.0], "wrong_pick": 0.0, "fail_pick": 0.0,
           "knocked": 0.0, "refused": 1.0, "arm_moved": 0,
           "counts": {"success": 0, "wrong_pick": 0, "fail_pick": 0, "knocked": 0, "refused": 10}}
    grounded = [{"rows": [row], "config": {}}]

    def results(function, task, variant=None):
        return grounded if function == "grasp_grounded" and variant == "grounded" else []

    md = grasp_section(results, SimpleNamespace(seeds=1))
    assert "grounded variant" in md and "| What is the weather like today (refused) | none | none | 1.00 |" in md
    assert "10/10 (0.72–1.00) | 0 of 10 |" in md and "Table 3" not in md
    assert grasp_section(lambda *a, **k: [], SimpleNamespace(seeds=1)) == ""


def test_the_grounder_section_shows_coverage_against_its_target_and_the_shares_acted_asked_refused(tmp_path):
    from ladybot.report.language import coverage_section

    cov = {"epsilon": 0.02, "sentences": 4,
           "coverage": [{"epsilon": 0.02, "target": 0.98, "covered": 147, "n": 150, "coverage": 0.98, "ci": [0.943, 0.993]},
                        {"epsilon": 0.1, "target": 0.9, "covered": 149, "n": 150, "coverage": 0.993, "ci": [0.963, 0.999]}],
           "outcomes": {"linear": {"act": 49, "ask": 1, "refuse": 0, "n": 50},
                        "none (fits several)": {"act": 0, "ask": 14, "refuse": 1, "n": 15}}}
    md = coverage_section(tmp_path, {"grounded": [cov]})
    assert "| 0.02 | 0.98 | 147/150 | 0.980 | 0.943–0.993 | yes |" in md
    assert "| 0.1 | 0.90 | 149/150 | 0.993 | 0.963–0.999 | no |" in md  # over-covered: the target is outside
    assert "| linear | 50 | 0.980 | 0.020 | 0.000 |" in md and "| none (fits several) | 15 | 0.000 | 0.933 | 0.067 |" in md
    assert (tmp_path / "grounder_coverage.png").stat().st_size > 1000
    assert coverage_section(tmp_path, {"bag": [None]}) == ""
