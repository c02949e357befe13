"""The choice rules on small hand-made figures whose right answers are stated in each test."""

from __future__ import annotations

import pytest

from sim.choice import best_mean, choose_opening, choose_planner, seed_table


def _result(seed: int, rates: dict[str, tuple[float, float | None]]) -> dict:
    """A ``sim evaluate`` results.json of one seed: per planner (single success, clutter attempt success)."""
    return {"config": {"seed": seed},
            "single": {p: {"success_rate": s} for p, (s, _) in rates.items()},
            "clutter": {p: {"attempt_success_rate": c} for p, (_, c) in rates.items()}}


def test_best_mean_takes_the_highest_mean_not_the_highest_figure():
    # a: (0.5 + 0.7) / 2 = 0.6; b has the single best figure, 0.9, but (0.9 + 0.1) / 2 = 0.5
    means, chosen = best_mean({"a": [0.5, 0.7], "b": [0.9, 0.1]})
    assert means == pytest.approx({"a": 0.6, "b": 0.5})
    assert chosen == "a"


def test_best_mean_tie_goes_to_the_first_listed():
    assert best_mean({"x": [0.25, 0.75], "y": [0.5, 0.5]})[1] == "x"  # both 0.5
    assert best_mean({"y": [0.5, 0.5], "x": [0.25, 0.75]})[1] == "y"


def test_best_mean_refuses_no_candidates():
    with pytest.raises(ValueError, match="no candidates"):
        best_mean({})


def test_seed_table_collects_each_planners_seeds_in_run_order():
    table = seed_table([_result(101, {"v8": (0.8, 0.6)}), _result(100, {"v8": (0.6, 0.4), "heuristic": (0.5, 0.3)})])
    single = table["v8"]["single_success"]
    assert single["per_seed"] == [0.8, 0.6] and single["seeds"] == [101, 100]
    assert single["mean"] == pytest.approx(0.7)
    assert single["stdev"] == pytest.approx(0.1414213562, abs=1e-9)  # sqrt(((0.1)^2 + (0.1)^2) / 1)
    assert table["v8"]["clutter_attempt_success"]["mean"] == pytest.approx(0.5)
    assert list(table) == ["v8", "heuristic"]
    assert table["heuristic"]["single_success"]["stdev"] == 0.0  # one seed: no spread


def test_seed_table_skips_a_setting_without_scenes():
    table = seed_table([_result(1, {"v4": (0.9, None)})])
    assert list(table["v4"]) == ["single_success"]


def test_choose_planner_weighs_single_and_clutter_equally():
    # v7: (0.90 + 0.70) / 2 = 0.80 over two seeds; v8: (0.85 + 0.80) / 2 = 0.825: v8 wins with the worse single rate
    table = seed_table([_result(100, {"v7": (0.9, 0.7), "v8": (0.8, 0.75)}),
                        _result(101, {"v7": (0.9, 0.7), "v8": (0.9, 0.85)})])
    means, chosen = choose_planner(table)
    assert means == pytest.approx({"v7": 0.8, "v8": 0.825})
    assert chosen == "v8"


def test_choose_planner_refuses_a_planner_without_clutter_figures():
    with pytest.raises(ValueError, match="clutter_attempt_success"):
        choose_planner(seed_table([_result(1, {"v4": (0.9, None)})]))


def test_choose_opening_on_the_simulation_alone():
    # x1.0: (0.8 + 0.5) / 2 = 0.65; x1.3: (0.9 + 0.6) / 2 = 0.75; x1.6: (0.95 + 0.45) / 2 = 0.70
    sim = {"1.0": {"single": 0.8, "clutter_attempts": 0.5}, "1.3": {"single": 0.9, "clutter_attempts": 0.6},
           "1.6": {"single": 0.95, "clutter_attempts": 0.45}}
    choice = choose_opening(sim)
    assert choice.chosen == 1.3
    assert choice.figures[1.6] == (0.95, 0.45)
    assert choice.means == pytest.approx({1.0: 0.65, 1.3: 0.75, 1.6: 0.70})


def test_the_cells_lifts_can_overturn_the_simulations_choice():
    # without the cell x1.6 wins (0.8 vs 0.7); with it x1.0: (0.7 + 0.7 + 0.9) / 3 = 0.767 vs (0.9 + 0.7 + 0.3) / 3
    sim = {"1.0": {"single": 0.7, "clutter_attempts": 0.7}, "1.6": {"single": 0.9, "clutter_attempts": 0.7}}
    cell = {"1": {"lifted": 0.9}, "1.6": {"lifted": 0.3}}  # "1" is the sweep's "1.0"
    assert choose_opening(sim).chosen == 1.6
    choice = choose_opening(sim, cell)
    assert choice.chosen == 1.0
    assert choice.figures[1.0] == (0.7, 0.7, 0.9)
    assert choice.means[1.6] == pytest.approx(1.9 / 3)


def test_choose_opening_names_a_scale_the_cell_lacks():
    with pytest.raises(KeyError, match="1.3"):
        choose_opening({"1.3": {"single": 1.0, "clutter_attempts": 1.0}}, {"1.0": {"lifted": 1.0}})
