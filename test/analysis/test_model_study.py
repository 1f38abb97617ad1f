"""The model-structure study (racecar_sim model-study): a tiny study through the CLI writes its
table and plots with fitted, predicted and published columns; a failing structure is a row with
its reason; bad options are one error line (exit 2); docs/model_study.md's comparison table is what the
study renders for the default car today. (A full study is too long for the suite: these use one
or two structures and a few evaluations.)"""
import csv
import math
from pathlib import Path

import pytest

from racecar_sim_ros.analysis.model_study import (BEGIN, END, StudyRow, car_structure, comparison_table,
                                                  enumerate_structures, readme_block, run_study)
from racecar_sim_ros.analysis.model_study.study import rank_rows
from racecar_sim_ros.cli.main import main
from racecar_sim_ros.cli.model_study import TABLE_FILE
from racecar_sim_ros.model import load_car
from racecar_sim_ros.model import structure as model_structure
from racecar_sim_ros.model.published import published_kept

REPO = Path(__file__).resolve().parents[2]
TINY = ["--starts", "1", "--local-fits", "1", "--max-evals", "4", "--no-progress"]


def _structures(tmp_path, text):
    p = tmp_path / "structures.yaml"
    p.write_text(text)
    return str(p)


def test_structures_are_every_combination_of_the_chosen_options():
    brush = model_structure.option("brush")
    ss = enumerate_structures(["brush"])
    assert [dict(s.choices)["brush"] for s in ss] == [c.name for c in brush.choices]
    assert ss[0].name == "today" and len({s.name for s in ss}) == len(ss)
    for s, c in zip(ss, brush.choices):
        assert [f.name for f in s.free] == [f.name for f in model_structure.BASE_FREE + c.free]
    n_all = 1
    for o in model_structure.OPTIONS:
        n_all *= len(o.choices)
    assert len(enumerate_structures()) == n_all


def test_tiny_study_writes_table_and_plots_and_reports_a_failing_structure(tmp_path, capsys):
    brush = model_structure.option("brush").choices[-1].name
    spec = _structures(tmp_path, f"""structures:
  - {{name: today}}
  - {{name: brush_{brush}, brush: {brush}, fixed: {{R_batt: 0.0658}}}}
  - {{name: impossible, fixed: {{I_max: -1.0}}}}
""")
    out = tmp_path / "study"
    rc = main(["model-study", "--structures", spec, "--out", str(out), *TINY])
    text = capsys.readouterr().out
    assert rc == 0, text
    for f in ("model_study.csv", "model_study.md", "model_study.json", "comparison_best.md", "ranking.png",
              "residuals.png", "figures.png"):
        assert (out / f).is_file() and (out / f).stat().st_size > 0, f
    rows = list(csv.DictReader((out / "model_study.csv").open()))
    assert [r["structure"] for r in rows][-1] == "impossible"
    assert {r["structure"] for r in rows} == {"today", f"brush_{brush}", "impossible"}
    head = rows[0].keys()
    for col in ("opt40_fitted", "opt40_paper", "t40_fitted", "opt100_predicted", "opt100_paper", "loss3_predicted",
                "spearman_predicted", "kept_predicted", "band_lo_predicted", "n_free", "predicted_error"):
        assert col in head, col
    by = {r["structure"]: r for r in rows}
    assert float(by["today"]["opt40_paper"]) == pytest.approx(4.03)
    assert by["today"]["n_free"] == "2" and by[f"brush_{brush}"]["n_free"] == "2"  # R_batt fixed, one added
    assert 3.0 <= float(by["today"]["opt100_predicted"]) <= 5.0
    assert "I_max" in by["impossible"]["status"] and by["impossible"]["opt40_fitted"] == "nan"
    md = (out / "model_study.md").read_text()
    assert "| **paper** |" in md and "impossible" in md and "Failed:" in md


@pytest.mark.parametrize("argv, words", [
    (["--options", "brush,nosuch"], ["model option 'nosuch' is unknown", "brush"]),
    (["--fit", "spearman"], ["cannot be fitted", "opt40"]),
    (["--fit", "opt41"], ["figure 'opt41' is unknown"]),
    (["--table", "--options", "brush"], ["--table"]),
])
def test_bad_options_are_one_error_line(argv, words, capsys, tmp_path):
    rc = main(["model-study", "--out", str(tmp_path), *argv, *TINY])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and err[0].startswith("racecar_sim model-study: error: ")
    for w in words:
        assert w in err[0]


def test_bad_structure_file_is_one_error_line(tmp_path, capsys):
    spec = _structures(tmp_path, "structures:\n  - {brush: nosuch}\n")
    rc = main(["model-study", "--structures", spec, "--out", str(tmp_path), *TINY])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and "structures[0]" in err and "'nosuch'" in err


def test_docs_comparison_table_is_the_default_cars_study_row():
    page = (REPO / TABLE_FILE).read_text()
    block = readme_block(page)
    assert block is not None, f"{TABLE_FILE} lacks the generated block {BEGIN} ... {END}"
    car = load_car()
    res = run_study(car, [car_structure(car.params)], ())
    assert not res.rows[0].failed, res.rows[0].reason
    assert block == comparison_table(res.rows[0]), \
        f"{TABLE_FILE} comparison table is stale: run `racecar_sim model-study --table --write-table`"
    # "kept" is the paper's kept set against our top 8 by A1 (its kept set is its top 8; no threshold given)
    row, kept = res.rows[0], published_kept()
    assert len(row.top) == len(kept) and row.figures["kept"] == len(set(row.top) & set(kept))
    assert row.figures["kept_thr"] == len(set(row.kept) & set(kept))


def test_write_table_replaces_only_the_block_of_docs_model_study(tmp_path, monkeypatch, capsys):
    """`--table --write-table` (run from the repository) rewrites docs/model_study.md's block and
    nothing else of the page: a stale copy becomes the page as it is in the repository."""
    page = (REPO / TABLE_FILE).read_text()
    begin, end = page.index(BEGIN) + len(BEGIN), page.index(END)
    (tmp_path / TABLE_FILE).parent.mkdir(parents=True)
    (tmp_path / TABLE_FILE).write_text(page[:begin] + "\n| stale |\n" + page[end:])
    monkeypatch.chdir(tmp_path)
    assert main(["model-study", "--table", "--write-table"]) == 0
    assert f"{TABLE_FILE}: comparison table updated" in capsys.readouterr().out
    assert (tmp_path / TABLE_FILE).read_text() == page


def _row(name, fitted, predicted, failed=False):
    return StudyRow(name, name, 2, {}, {}, "", not failed, failed, "x" if failed else "", 1, 0.0,
                    fitted_error=fitted, predicted_error=predicted)


def test_ranking_puts_structures_that_miss_their_fitted_figures_after_those_that_meet_them():
    rows = rank_rows([_row("missed", 1.5, 0.5), _row("met_worse", 0.9, 2.0), _row("met_better", 0.0, 1.0),
                  _row("failed", math.nan, math.inf, failed=True), _row("unfitted", math.nan, 1.5)])
    assert [r.name for r in rows] == ["met_better", "unfitted", "met_worse", "missed", "failed"]
    assert [r.rank for r in rows] == [1, 2, 3, 4, 5]
