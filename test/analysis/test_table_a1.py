"""Table A1 like the paper's (issue 29): the two outputs tied by a t*/v, the default comparison on
the event time, and the terms behind the inputs that are more than 3x off (docs/table_a1.md)."""
from __future__ import annotations

import math
import re
import subprocess
import sys
from pathlib import Path

import pytest

from racecar_sim_ros.analysis.sensitivity import compare_published, screen
from racecar_sim_ros.analysis.sensitivity.compare import DEFAULT_OUTPUT
from racecar_sim_ros.analysis.sensitivity.terms import TERM_INPUTS, explain_a1
from racecar_sim_ros.cli.main import main
from racecar_sim_ros.cli.screen import COMPARE_OUTPUT
from racecar_sim_ros.model import load_car
from racecar_sim_ros.model.published import published_kept

DOC = Path(__file__).resolve().parents[2] / "docs" / "table_a1.md"


@pytest.fixture(scope="module")
def car():
    return load_car()


@pytest.fixture(scope="module")
def terms(car):
    return explain_a1(car)


def test_outputs_tied_by_a_t_over_v(terms):
    """dv/v = (a t*/v) dt/t at the event: the measured A1 ratio of the two outputs is the factor."""
    assert 0.2 < terms.factor < 0.8
    assert terms.measured_factor == pytest.approx(terms.factor, rel=0.1)
    for r in terms.rows:
        if r.a1_time_pct > 1e-3:
            assert r.a1_speed_pct / r.a1_time_pct == pytest.approx(terms.factor, rel=0.25), r.name


def test_every_input_of_the_issue_has_a_term(terms):
    assert [r.name for r in terms.rows] == list(TERM_INPUTS)
    for r in terms.rows:
        assert math.isfinite(r.size_rel_pct) and r.size_rel_pct >= 0 and r.a1_published_pct > 0, r
    by = {r.name: r for r in terms.rows}
    # eq. 9 has L_s + L_r only: their A1 go as L_r : L_s, whatever the run (published: 2.4 : 1)
    car_ratio = by["L_r"].size / by["L_s"].size
    assert by["L_r"].a1_time_pct / by["L_s"].a1_time_pct == pytest.approx(car_ratio, rel=0.05)
    # eq. 8 has the product mu_bearing * d: equal A1 (as the paper's)
    assert by["d"].a1_time_pct == pytest.approx(by["mu_bearing"].a1_time_pct, rel=0.05)
    # the front wheels' J_f / R^2 is a percent of the equivalent mass; the paper's A1 needs 18x less
    assert 1.0 < by["J_f"].size_rel_pct < 2.0 and by["J_f"].required_rel_pct < 0.2


def test_default_comparison_keeps_seven_of_eight(car):
    """The default comparison (event time) keeps >= 7 of the paper's 8; the speed at t* keeps 3."""
    assert DEFAULT_OUTPUT == COMPARE_OUTPUT == "event_time"  # the CLI's copy (its parser imports no numpy)
    t = screen(car, output="event_time")
    v = screen(car, output="speed_at_t_star")
    c = compare_published(t, other=v)
    assert c.output == "event_time" and c.other_output == "speed_at_t_star"
    assert c.overlap_count >= 7
    assert len([n for n in published_kept() if n in c.other_kept]) <= 4
    assert all(r.a1_other_pct == pytest.approx(v.row(r.name).a1_pct) for r in c.rows)
    text = c.text()
    assert "A1 time" in text and "A1 speed" in text and "with output speed_at_t_star" in text


def test_compare_published_command_shows_both_outputs(capsys):
    assert main(["compare-published", "--inputs", "U,m0,eta,R,U_brush", "--no-progress"]) == 0
    out = capsys.readouterr().out
    assert "output event_time = " in out and "beside it (A1 speed) output speed_at_t_star" in out
    assert main(["compare-published", "--output", "speed_at_t_star", "--inputs", "U,m0,eta", "--no-progress"]) == 0
    out = capsys.readouterr().out
    assert "output speed_at_t_star = " in out and "with output event_time: rho" in out


def test_explain_a1_command_and_doc(capsys, terms):
    assert main(["explain-a1"]) == 0
    out = capsys.readouterr().out
    for n in TERM_INPUTS:
        assert re.search(rf"^{n} ", out, re.M), n
    doc = DOC.read_text()
    assert "racecar_sim explain-a1" in doc
    # the doc quotes the command's factor and every input's ratio to 2 digits
    assert f"{terms.factor:.3f}" in doc
    for r in terms.rows:
        assert f"| {r.name} |" in doc.replace("`", ""), r.name


def test_screen_export_survives_its_submodules_import():
    """Importing analysis.sensitivity.screen (as terms and montecarlo do) leaves the package's
    ``screen`` the function, in a fresh interpreter."""
    code = ("import racecar_sim_ros.analysis.sensitivity.montecarlo\n"
            "from racecar_sim_ros.analysis.sensitivity import screen\n"
            "print(callable(screen) and screen.__module__)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "racecar_sim_ros.analysis.sensitivity.screen"


def test_linear_brush_calibration_keeps_the_papers_set(car):
    """docs/table_a1.md's brush: linear car (I_brush_ref 34 A, R_batt and I_max as
    `racecar_sim calibrate` fits them there): all 8 published kept inputs, U_brush 4th, rho up."""
    lin = car.with_params(brush_model=2.0, I_brush_ref=34.0, R_batt=0.039208, I_max=239.05)
    base = compare_published(screen(car, output="event_time"))
    c = compare_published(screen(lin, output="event_time"))
    assert c.overlap_count == 8 and base.overlap_count == 7
    assert next(r.rank_ours for r in c.rows if r.name == "U_brush") <= 5
    assert c.spearman_rho > base.spearman_rho + 0.01
