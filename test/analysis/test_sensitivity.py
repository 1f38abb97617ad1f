"""The filtering process (core.sensitivity): method checks on known functions, the real car, the
measured-voltage case, the nonlinear checks, the global screens, outputs, executors, bad input."""
import json
import math
from pathlib import Path

import numpy as np
import pytest

from racecar_sim_ros.model import Event, load_car, simulate, simulate_batch
from racecar_sim_ros.analysis.executor import DaskExecutor, Executor, ExecutorError, LocalExecutor, get_executor
from racecar_sim_ros.model.params import INPUTS
from racecar_sim_ros.analysis.sensitivity import (PUBLISHED_A1_A2, PUBLISHED_KEPT, Budget, CarModel, FunctionModel,
                                              OutputSpec, SensitivityError, compare_published, crossing_interp,
                                              jcgm_numerical_tolerance, load_published, monte_carlo,
                                              morris_screen, screen, sobol_indices)
from racecar_sim_ros.measured import VoltageSeries

REPO = Path(__file__).resolve().parents[2]


def main(argv):
    """`racecar_sim screen ARGS` (the screen command through the one command line)."""
    from racecar_sim_ros.cli.main import main as _cli

    return _cli(["screen", *argv])
KMH = 3.6


class CountingExecutor(Executor):
    """The in-process executor, counting the batch calls (tasks) it runs."""

    name = "counting"

    def __init__(self):
        self.tasks = 0
        self.rows = []

    @property
    def n_workers(self):
        return 1

    def map(self, fn, tasks, on_done=None):
        tasks = list(tasks)
        self.tasks += len(tasks)
        self.rows += [t[1].shape[0] for t in tasks]
        return LocalExecutor().map(fn, tasks, on_done)


@pytest.fixture(scope="module")
def car():
    return load_car()


@pytest.fixture(scope="module")
def car_screen(car):
    return screen(car)


# ------------------------------------------------------------------------------------------
# the method on functions with known derivatives
# ------------------------------------------------------------------------------------------
def linear_model(a=(2.0, -3.0, 0.5, 7.0), x0=(1.0, 2.0, 4.0, 0.3), u=(0.1, 0.05, 0.4, 0.01), c=5.0):
    a = np.array(a)
    return FunctionModel(lambda X: X @ a + c, ["a", "b", "c", "d"], x0, u), a


def test_screen_reproduces_derivatives_of_a_linear_function():
    m, a = linear_model()
    r = screen(m, delta=0.05)
    y0 = float(np.dot(a, m.x0) + 5.0)
    assert r.y0 == pytest.approx(y0, rel=1e-14)
    for j, n in enumerate(m.names):
        row = r.row(n)
        for d in (row.derivative, row.derivative_forward, row.derivative_backward, row.derivative_central):
            assert d == pytest.approx(a[j], rel=1e-9)
        assert row.a1_pct == pytest.approx(abs(a[j] * m.x0[j] * 0.05 / y0) * 100, rel=1e-9)
        assert row.contribution == pytest.approx(abs(a[j]) * m.uncertainty[j], rel=1e-9)
        assert row.nonlinearity < 1e-6 and not row.nonlinear
    assert r.delta_y == pytest.approx(math.sqrt(np.sum((a * m.uncertainty) ** 2)), rel=1e-9)
    assert r.n_runs == 1 + 2 * 4


def test_screen_derivative_errors_on_quadratic_and_smooth_functions():
    q = np.array([1.5, -0.7, 3.0])
    x0 = np.array([1.2, 2.5, 0.4])
    m = FunctionModel(lambda X: (X ** 2) @ q + 1.0, ["p", "q", "r"], x0, [0.1, 0.1, 0.1])
    delta = 0.05
    r = screen(m, delta=delta, nonlinear_tol=0.02)
    for j, n in enumerate(m.names):
        row = r.row(n)
        exact = 2 * q[j] * x0[j]
        # central differences are exact for a quadratic, forward ones are off by q*delta*x
        assert row.derivative_central == pytest.approx(exact, rel=1e-9)
        assert row.derivative_forward == pytest.approx(q[j] * x0[j] * (2 + delta), rel=1e-9)
        # |forward - central| / |central| = delta / 2 = 2.5 %: flagged at 2 %, not at 5 %
        assert row.nonlinearity == pytest.approx(delta / 2, rel=1e-6) and row.nonlinear
    assert not screen(m, delta=delta).flagged_nonlinear
    rc = screen(m, delta=delta, derivative="central")
    assert all(rc.row(n).derivative == pytest.approx(2 * q[j] * x0[j], rel=1e-9) for j, n in enumerate(m.names))
    # a transcendental function: central error ~ (delta x)^2 / 6 * f'''
    f = FunctionModel(lambda X: np.exp(X[:, 0]) + np.sin(X[:, 1]), ["e", "s"], [0.7, 1.1])
    rf = screen(f, delta=0.01, derivative="central")
    assert rf.row("e").derivative == pytest.approx(math.exp(0.7), rel=(0.007 ** 2) / 6 * 1.01)
    assert rf.row("s").derivative == pytest.approx(math.cos(1.1), rel=2e-4)


@pytest.mark.parametrize("delta,total,n,rounding", [(0.05, 0.10, None, True), (0.05, 0.10, None, False),
                                                    (0.01, 0.05, 10, False), (0.2, 0.3, 3, True)])
def test_a1_a2_identity(delta, total, n, rounding):
    m, _ = linear_model()
    r = screen(m, delta=delta, budget=Budget(total, n, rounding))
    b = Budget(total, n, rounding).share(4)
    assert r.budget_per_input == b
    for row in r.rows:
        assert row.a1_pct * row.a2_pct == pytest.approx(1e4 * delta * b, rel=1e-12)
    assert r.a1_a2_product == pytest.approx(1e4 * delta * b)


def test_budget_share_and_paper_rounding():
    assert Budget().share(29) == pytest.approx(0.10 / math.sqrt(29))
    assert Budget().share(29) == pytest.approx(0.018570, abs=1e-6)
    assert Budget(paper_rounding=True).share(29) == 0.02
    assert 1e4 * 0.05 * Budget(paper_rounding=True).share(29) == pytest.approx(10.0)  # A1*A2 = 10
    assert Budget(n=4).share(29) == pytest.approx(0.05)
    assert Budget(per_input=0.03).share(29) == 0.03


def test_published_table_satisfies_the_identity_and_matches_the_shared_copy():
    for name, a1, a2 in PUBLISHED_A1_A2:
        # A1*A2 = 10 up to the rounding of the printed A1 (half a unit of its last decimal)
        decimals = len(repr(a1).split(".")[1])
        assert a1 * a2 == pytest.approx(10.0, rel=0.5 * 10 ** -decimals / a1 + 1e-5), name
    assert sorted(n for n, _, _ in PUBLISHED_A1_A2) == sorted(INPUTS)
    shipped = REPO / "config" / "reference" / "tableA1_A2.csv"
    assert load_published(shipped) == load_published(None)  # the embedded copy is the shipped one


def test_within_allowed_equals_contribution_within_share():
    m, _ = linear_model(u=(0.5, 0.001, 0.4, 0.0001))
    r = screen(m, budget=Budget(0.10, n=4))
    for row in r.rows:
        assert row.within_allowed == (row.contribution_rel_pct <= r.budget_per_input * 100 * (1 + 1e-9))
    assert [x.within_allowed for x in r.rows].count(False) >= 1


def test_ranking_threshold_and_top_k():
    m, a = linear_model()
    r = screen(m, threshold_pct=5.0)
    a1 = [x.a1_pct for x in r.rows]
    assert a1 == sorted(a1, reverse=True) and [x.rank for x in r.rows] == [1, 2, 3, 4]
    assert r.kept == [x.name for x in r.rows if x.a1_pct >= 5.0]
    assert screen(m, top_k=2).kept == r.names[:2]
    assert screen(m, threshold_pct=0).kept == r.names


def test_band_against_monte_carlo_on_a_linear_model():
    t = np.linspace(0.1, 1, 10)
    a = np.array([1.0, -2.0, 0.5])
    m = FunctionModel(lambda X: np.c_[X @ a, np.outer(X @ a, t)], ["a", "b", "c"], [1.0, 2.0, 3.0],
                      [0.1, 0.05, 0.2], band_t=t)
    r = screen(m)
    y0 = float(a @ m.x0)
    assert np.allclose(r.band.dv, r.delta_y * t, rtol=1e-9)
    mc = monte_carlo(m, n_samples=20000, seed=3, reference=r)
    assert mc.std == pytest.approx(r.delta_y, rel=0.03)
    assert np.allclose(mc.band_std, r.band.dv, rtol=0.03)
    assert mc.r_squared == pytest.approx(1.0, abs=1e-12)
    assert not mc.output_flagged and not mc.flagged_inputs
    assert mc.mean == pytest.approx(y0, abs=4 * r.delta_y / math.sqrt(20000))


def test_monte_carlo_flags_a_nonlinear_output_and_input():
    # y = x1 + 30 x2^2 near x2 = 0.02 with a large uncertainty of x2: the linearisation misses it
    m = FunctionModel(lambda X: X[:, 0] + 30 * X[:, 1] ** 2, ["lin", "sq"], [1.0, 0.02], [0.01, 0.05])
    mc = monte_carlo(m, n_samples=5000, seed=0)
    assert mc.output_flagged and mc.std_rel_diff > 0.5 and not mc.jcgm_validated
    assert mc.r_squared < 0.9
    # the linear input agrees; the squared one is nonlinear but its MC slope matches the
    # derivative at the nominal point to first order, so the output flag is what catches it here
    assert "lin" not in mc.flagged_inputs


def test_jcgm_tolerance():
    assert jcgm_numerical_tolerance(0.0123, 2) == pytest.approx(0.0005)
    assert jcgm_numerical_tolerance(4.7, 1) == pytest.approx(0.5)
    assert math.isnan(jcgm_numerical_tolerance(0.0))


def test_monte_carlo_seed_reproducibility_and_truncation():
    m, _ = linear_model()
    a = monte_carlo(m, n_samples=500, seed=11)
    b = monte_carlo(m, n_samples=500, seed=11)
    c = monte_carlo(m, n_samples=500, seed=12)
    assert np.array_equal(a.y, b.y) and np.array_equal(a.X, b.X)
    assert not np.array_equal(a.y, c.y)
    # draws outside a bound are redrawn and counted (truncated distribution)
    mb = FunctionModel(lambda X: X[:, 0], ["eta"], [0.97], [0.02], bounds=([0.0], [1.0]))
    r = monte_carlo(mb, n_samples=4000, seed=1)
    assert r.X.max() <= 1.0 and r.n_truncated > 0 and r.inputs[0].truncated == r.n_truncated


def test_morris_on_known_functions():
    a = np.array([10.0, 1.0, 0.1])
    m = FunctionModel(lambda X: X @ a + 1.0, ["big", "mid", "small"], [1.0, 1.0, 1.0], [0.1, 0.1, 0.1])
    res = morris_screen(m, trajectories=10, seed=4)
    width = 2 * math.sqrt(3) * 0.1
    assert np.allclose(res.mu_star, np.abs(a) * width, rtol=1e-9)
    assert np.allclose(res.sigma, 0, atol=1e-9)
    assert res.ranking == ["big", "mid", "small"] and not res.interacting
    # an interaction: the effect of x1 depends on x2 -> sigma comparable to mu*
    mi = FunctionModel(lambda X: X[:, 0] * X[:, 1], ["x1", "x2"], [0.0, 0.0], [1.0, 1.0])
    ri = morris_screen(mi, trajectories=20, seed=1)
    assert set(ri.interacting) == {"x1", "x2"}
    r2 = morris_screen(mi, trajectories=20, seed=1)
    assert np.array_equal(ri.mu_star, r2.mu_star)


def test_sobol_on_ishigami_and_budget():
    def ishigami(X):
        return np.sin(X[:, 0]) + 7 * np.sin(X[:, 1]) ** 2 + 0.1 * X[:, 2] ** 4 * np.sin(X[:, 0])

    u = math.pi / math.sqrt(3)  # x0 +- sqrt(3) u = [-pi, pi]
    m = FunctionModel(ishigami, ["x1", "x2", "x3"], [0.0, 0.0, 0.0], [u, u, u])
    s = sobol_indices(m, n_base=4096, max_runs=30000, distribution="uniform", seed=2)
    assert np.allclose(s.S1, [0.3139, 0.4424, 0.0], atol=0.04)
    assert np.allclose(s.ST, [0.5576, 0.4424, 0.2437], atol=0.04)
    assert s.interaction[2] > 0.2  # x3 acts only through its interaction with x1
    assert s.n_runs == 4096 * 5
    with pytest.raises(SensitivityError, match="need >= 8"):
        sobol_indices(m, max_runs=30)
    with pytest.raises(SensitivityError, match="power of 2"):
        sobol_indices(m, n_base=100)
    with pytest.raises(SensitivityError, match="more than max_runs"):
        sobol_indices(m, n_base=1024, max_runs=1000)
    s_auto = sobol_indices(m, max_runs=1000, distribution="uniform", seed=2)
    assert s_auto.n_base == 128 and s_auto.n_runs <= 1000


def test_crossing_interp_on_polynomials():
    tg = np.linspace(0, 2, 41)
    C = np.vstack([tg ** 2, 3 * tg, tg ** 3 + tg])
    Q = np.vstack([tg ** 3, np.sin(tg), tg])
    tc, q, ok = crossing_interp(tg, C, Q, 1.7)
    assert ok.all()
    roots = np.array([math.sqrt(1.7), 1.7 / 3, np.roots([1, 0, 1, -1.7]).real[np.isreal(np.roots([1, 0, 1, -1.7]))][0]])
    assert np.allclose(tc, roots, atol=1e-9)
    assert q[0] == pytest.approx(roots[0] ** 3, abs=1e-9) and q[1] == pytest.approx(math.sin(roots[1]), abs=1e-5)
    _, _, ok2 = crossing_interp(tg, C, Q, 100.0)
    assert not ok2.any()


# ------------------------------------------------------------------------------------------
# the real car
# ------------------------------------------------------------------------------------------
def test_car_screen_basic_properties(car, car_screen):
    r = car_screen
    assert r.names and sorted(r.names) == sorted(INPUTS) and len(r.rows) == 29
    assert r.y0 == pytest.approx(40 / KMH, rel=1e-6)  # speed at t*: the target speed
    t40 = simulate(car.params, Event.speed_kmh(40)).event_time
    assert r.meta["t_star_s"] == pytest.approx(t40, abs=1e-9)
    assert r.n_runs == 1 + 59  # nominal event run + the 59 screen runs
    assert r.meta["voltage_source"] == "table1"
    # A1 of U against an independent run at U * 1.05
    P = np.stack([car.params.as_array(), car.params.perturbed("U", 1.05).as_array()])
    b = simulate_batch(P, Event.duration(t40), sample_t=[t40])
    v = b.sample("v")[:, 0]
    assert r.row("U").a1_pct == pytest.approx(abs(v[1] - v[0]) / v[0] * 100, rel=1e-9)
    for row in r.rows:
        if row.a1_pct > 0:
            assert row.a1_pct * row.a2_pct == pytest.approx(1e4 * 0.05 * r.budget_per_input, rel=1e-9)
        else:  # an input without any effect (e.g. friction while the tyres never slip) may have any uncertainty
            assert row.a2_pct == math.inf and row.within_allowed
        assert row.derivative_central == pytest.approx((row.y_plus - row.y_minus) / (2 * 0.05 * row.nominal), rel=1e-12)
    assert r.row("U").derivative > 0 and r.row("m0").derivative < 0  # more voltage faster, more mass slower
    assert "U" in r.kept and r.row("U").rank == 1
    assert not r.row("U").within_allowed  # Table 1's +-5 % on U alone exceeds a 1.86 % share
    assert r.row("eta").outside_range == "+"  # 0.97 * 1.05 > 1: marked, evaluated as an extension
    # the Gaussian band: positive along the run, and at t* equal to Delta y (the same output)
    assert np.all(r.band.dv > 0) and r.band.t[-1] == pytest.approx(r.meta["t_star_s"])
    assert r.band.dv[-1] == pytest.approx(r.delta_y, rel=1e-9)
    lo, hi = r.band.relative_range()
    assert 0 < lo <= hi < 50


def test_car_screen_is_one_batch_call(car):
    ex = CountingExecutor()
    model = CarModel(car, executor=ex)
    screen(model)
    assert ex.tasks == 1 and ex.rows == [59]


def test_pair_input_moves_mu_s_and_mu_c_together(car):
    m = CarModel(car, inputs=["mu_s_mu_c", "U"])
    X = np.array([[0.99, 48.0]])
    P, scale = m.to_rows(X)
    from racecar_sim_ros.model.params import IDX
    assert P[0, IDX["mu_s"]] == pytest.approx(0.99)
    assert P[0, IDX["mu_c"]] == pytest.approx(car.params.mu_c * 0.99 / car.params.mu_s)
    assert scale[0] == 1.0


def test_other_outputs(car):
    ev = Event.speed_kmh(40)
    nominal = simulate(car.params, ev, record_dt=None)
    r = screen(car, output="event_time")
    assert r.output_unit == "s" and r.y0 == pytest.approx(nominal.event_time, abs=1e-9)
    assert r.row("U").derivative < 0 and r.row("m0").derivative > 0
    re = screen(car, output="energy", inputs=["U", "m0", "C"])
    assert re.output_unit == "J"
    assert re.y0 == pytest.approx(nominal.final_state["E_cons"], rel=2e-3)  # final state is the step end
    assert re.row("m0").derivative > 0  # a heavier car needs more energy to reach 40 km/h
    d100 = simulate(car.params, Event.distance(100.0), record_dt=None)
    rd = screen(car, event=Event.distance(100.0), output="speed_at_distance", inputs=["U", "m0"])
    assert rd.y0 == pytest.approx(d100.final_state["v"], rel=1e-3)
    assert rd.row("U").derivative > 0
    assert rd.band is not None and rd.band.t[-1] == pytest.approx(d100.event_time, abs=1e-9)


def test_published_comparison_runs_and_reports(car_screen):
    c = compare_published(car_screen)
    assert len(c.rows) == 29 and [r.rank_published for r in c.rows] == list(range(1, 30))
    assert -1 <= c.spearman_rho <= 1 and c.kept_published == list(PUBLISHED_KEPT)
    assert c.overlap == [n for n in PUBLISHED_KEPT if n in car_screen.kept]
    assert "Spearman" in c.text()
    # what this model reached so far (see the report): a clearly positive rank correlation
    assert c.spearman_rho > 0.3


# ------------------------------------------------------------------------------------------
# the measured-voltage case
# ------------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def measured(car):
    """The battery terminal voltage U - R_batt I of the nominal Thevenin run, as if a logger at the
    battery had recorded it (1 kS/s). (The simulation's U_term is the motor-side voltage while the
    current limiter holds the current, so it is not what a battery logger sees.)"""
    r = simulate(car.params, Event.speed_kmh(40), record_dt=1e-3)
    t_end = 6.0
    t = np.arange(0, t_end, 1e-3)
    u = car.params.U - car.params.R_batt * np.interp(t, r.t, r["I"])
    return VoltageSeries.from_samples(t, u, lowpass=False, align="start", uncertainty_v=0.1)


def test_measured_voltage_reproduces_the_thevenin_run(car, measured):
    t_th = simulate(car.params, Event.speed_kmh(40)).event_time
    t_ms = simulate(car.params, Event.speed_kmh(40), supply=measured.supply).event_time
    assert t_ms == pytest.approx(t_th, abs=0.02)


def test_measured_voltage_screen(car, measured, car_screen):
    ex = CountingExecutor()
    sup = measured.supply
    r = screen(CarModel(car, supply=sup, executor=ex))
    assert ex.tasks == 3 and sorted(ex.rows) == [1, 1, 57]  # U rows run with a scaled series
    assert r.meta["voltage_source"] == "measured"
    u = r.row("U")
    assert u.uncertainty == 0.1
    t_star = r.meta["t_star_s"]
    from racecar_sim_ros.measured import time_weighted_mean
    assert u.nominal == pytest.approx(time_weighted_mean(sup.t, sup.u, 0, t_star))
    b = simulate_batch(car.params.as_array()[None, :], Event.duration(t_star), sup.scaled(1.05), sample_t=[t_star])
    assert u.y_plus == pytest.approx(b.sample("v")[0, 0], rel=1e-12)
    # U is now known to 0.1 V instead of 2.4 V: the output and band uncertainty drop
    assert r.delta_y < 0.6 * car_screen.delta_y
    assert r.band.dv[-1] < car_screen.band.dv[-1]
    rep = r.to_report_dict()
    assert rep["voltage_source"] == "measured" and rep["voltage_uncertainty"] == 0.1


def test_measured_voltage_monte_carlo_uses_stratified_u_levels(car, measured):
    m = CarModel(car, supply=measured.supply, inputs=["U", "m0", "eta"], u_levels=8)
    mc = monte_carlo(m, n_samples=64, seed=5)
    assert np.unique(mc.X[:, 0]).size <= 8
    assert mc.std > 0 and np.isfinite(mc.mean)


def test_measured_series_too_short(car, measured):
    sup = measured.supply
    short = type(sup)(sup.t[:1000], sup.u[:1000], 0.1)
    with pytest.raises(SensitivityError, match="covers"):
        CarModel(car, supply=short)


# ------------------------------------------------------------------------------------------
# nonlinear check on the car: band against Monte Carlo on a near-linear case
# ------------------------------------------------------------------------------------------
def test_car_band_against_monte_carlo_near_linear(car):
    small = {n: 0.1 * v for n, v in car.uncertainty.items()}
    model = CarModel(car, uncertainty=small, n_band=40)
    r = screen(model)
    mc = monte_carlo(model, n_samples=1500, seed=1, reference=r)
    assert mc.std == pytest.approx(r.delta_y, rel=0.1)
    assert mc.band_max_rel_diff() < 0.15
    assert mc.r_squared > 0.98


def test_car_monte_carlo_seed_reproducible(car):
    kw = dict(inputs=["U", "m0", "eta", "R"], n_band=10)
    a = monte_carlo(car, n_samples=40, seed=9, **kw)
    b = monte_carlo(car, n_samples=40, seed=9, **kw)
    assert np.array_equal(a.y, b.y) and a.std == b.std


def test_car_morris_and_sobol_small(car):
    mo = morris_screen(car, trajectories=3, seed=0, inputs=["U", "m0", "C", "J_f"])
    assert mo.n_runs == 1 + 1 + 3 * 5  # nominal event run, nominal, trajectories
    assert mo.ranking[0] == "U"
    so = sobol_indices(car, n_base=8, max_runs=100, seed=0, inputs=["U", "m0", "J_f"])
    assert so.n_runs == 1 + 8 * 5 and np.all(np.isfinite(so.ST))


# ------------------------------------------------------------------------------------------
# outputs: data and pictures
# ------------------------------------------------------------------------------------------
def test_result_files(car_screen, tmp_path):
    r = car_screen
    csv_text = r.to_csv(tmp_path / "s.csv")
    lines = csv_text.strip().splitlines()
    assert len(lines) == 30 and lines[0].startswith("name,unit,nominal")
    d = json.loads((tmp_path / "s.json").write_text(r.to_json()) and (tmp_path / "s.json").read_text())
    assert d["y0"] == r.y0 and len(d["inputs"]) == 29 and d["kept"] == r.kept
    assert d["band"]["rel_pct_min_1_40_kmh"] == pytest.approx(r.band.relative_range()[0])
    assert len(r.band.to_csv().strip().splitlines()) == 1 + r.band.t.size
    c = compare_published(r)
    assert json.loads(c.to_json())["spearman_rho"] == pytest.approx(c.spearman_rho)
    assert len(c.to_csv().strip().splitlines()) == 30


def test_report_dict_matches_the_message_definition(car_screen):
    msg = (REPO / "msg_defs" / "msg" / "SensitivityReport.msg").read_text()
    fields = [ln.split()[1] for ln in msg.splitlines() if ln.strip() and not ln.startswith("#")]
    fields = [f for f in fields if f != "header"]
    rep = car_screen.to_report_dict()
    assert sorted(rep) == sorted(fields)
    assert rep["inputs"] == car_screen.names and len(rep["a1_pct"]) == 29


def test_plots_are_written(car_screen, tmp_path):
    from racecar_sim_ros.plots.sensitivity import save_all
    m, _ = linear_model()
    mc = monte_carlo(m, n_samples=200, seed=0)
    mo = morris_screen(m, trajectories=4)
    so = sobol_indices(m, n_base=16, max_runs=200)
    paths = save_all(tmp_path, car_screen, compare_published(car_screen), mc, mo, so)
    names = sorted(p.name for p in paths)
    assert names == sorted(["fig6_speed_band.png", "fig7_a1.png", "fig8_a2.png", "compare_published.png",
                            "monte_carlo.png", "morris.png", "sobol.png"])
    for p in paths:
        data = p.read_bytes()
        assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 10000


def test_command_line(tmp_path, capsys):
    rc = main(["--compare-published", "--inputs", "U,m0,eta,R,i12,R_s,R_r,U_brush,C", "--monte-carlo", "30",
               "--no-progress", "--out", str(tmp_path)])
    out = capsys.readouterr().out
    assert rc == 0 and "Spearman" in out and "kept set overlap" in out and "Monte Carlo" in out
    for f in ("screen.csv", "screen.json", "band.csv", "compare_published.txt", "fig6_speed_band.png",
              "fig7_a1.png", "fig8_a2.png", "compare_published.png", "monte_carlo.json"):
        assert (tmp_path / f).is_file(), f
    rc = main(["--delta", "1.5"])
    err = capsys.readouterr().err
    assert rc == 2 and "delta = 1.5" in err


def test_command_line_measured_voltage(tmp_path, capsys, measured):
    p = tmp_path / "u.csv"
    s = measured.supply
    rows = [f"{t:.6f},{u:.6f}" for t, u in zip(s.t, s.u)]
    rows[100] = f"{s.t[100]:.6f},nan"
    p.write_text("t_s,u_V\n" + "\n".join(rows) + "\n")
    assert main(["--voltage-csv", str(p), "--inputs", "U,m0"]) == 2
    assert "NaN" in capsys.readouterr().err
    assert main(["--voltage-csv", str(p), "--voltage-repair", "--inputs", "U,m0", "--out", str(tmp_path / "o"),
                 "--no-plots"]) == 0
    out = capsys.readouterr().out
    assert "1 NaN/Inf dropped" in out and "U from measured" in out
    assert json.loads((tmp_path / "o" / "measured_voltage.json").read_text())["repair"]["nan_dropped"] == 1


# ------------------------------------------------------------------------------------------
# executors
# ------------------------------------------------------------------------------------------
def test_dask_local_cluster_gives_the_same_numbers(car):
    distributed = pytest.importorskip("distributed")
    kw = dict(inputs=["U", "m0", "eta", "R", "C"], n_band=20, chunk_rows=16)
    local = monte_carlo(car, n_samples=64, seed=2, **kw)
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None) as cl:
        ex = get_executor(cl.scheduler_address)
        assert isinstance(ex, DaskExecutor) and ex.n_workers == 2
        try:
            done = []
            model = CarModel(car, executor=ex, **kw)
            remote = monte_carlo(model, n_samples=64, seed=2, progress=done.append)
            assert sum(done) == 64
        finally:
            ex.close()
    # the kernel is deterministic per row; allow for last-bit differences between processes
    np.testing.assert_allclose(remote.y, local.y, rtol=1e-12, atol=0)
    np.testing.assert_allclose(remote.band_std, local.band_std, rtol=1e-9, atol=1e-15)


def test_local_process_pool_gives_the_same_numbers(car):
    kw = dict(inputs=["U", "m0"], n_band=10, chunk_rows=8)
    a = monte_carlo(car, n_samples=32, seed=4, **kw)
    with LocalExecutor(processes=2) as ex:
        b = monte_carlo(CarModel(car, executor=ex, **kw), n_samples=32, seed=4)
    np.testing.assert_allclose(b.y, a.y, rtol=1e-12, atol=0)


@pytest.mark.parametrize("spec", ["nonsense", "processes:x", "processes:0", 3.5])
def test_bad_executor_specs(spec):
    with pytest.raises(ExecutorError):
        get_executor(spec)


def test_unreachable_scheduler_is_a_clear_error():
    pytest.importorskip("distributed")
    with pytest.raises(ExecutorError, match="cannot connect"):
        DaskExecutor("tcp://127.0.0.1:9", timeout_s=1.0)


# ------------------------------------------------------------------------------------------
# bad input
# ------------------------------------------------------------------------------------------
@pytest.mark.parametrize("delta", [0.0, -0.05, 1.0, 1.5, math.nan, "0.05", True])
def test_bad_delta(delta):
    m, _ = linear_model()
    with pytest.raises(SensitivityError, match="delta"):
        screen(m, delta=delta)


@pytest.mark.parametrize("kw,needle", [
    (dict(total=0.0), "budget total"), (dict(total=-0.1), "budget total"), (dict(total=10.0), "fraction"),
    (dict(total=math.inf), "budget total"), (dict(n=0), "budget n"), (dict(per_input=0.0), "per_input"),
])
def test_bad_budget(kw, needle):
    with pytest.raises(SensitivityError, match=needle):
        Budget(**kw)


def test_bad_names_and_settings(car):
    with pytest.raises(SensitivityError, match=r"unknown input\(s\) \['mass'\]"):
        screen(car, inputs=["U", "mass"])
    with pytest.raises(SensitivityError, match="uncertainty: unknown input"):
        CarModel(car, uncertainty={"voltage": 1.0})
    with pytest.raises(SensitivityError, match="more than once"):
        CarModel(car, inputs=["U", "U"])
    with pytest.raises(SensitivityError, match="unknown setting"):
        screen(car, evnt=Event.speed_kmh(40))
    with pytest.raises(SensitivityError, match="output 'velocity' unknown"):
        OutputSpec("velocity")
    with pytest.raises(SensitivityError, match="needs a speed or distance event"):
        CarModel(car, event=Event.duration(3.0), output="event_time")
    with pytest.raises(SensitivityError, match="needs distance_m"):
        CarModel(car, output="speed_at_distance")
    with pytest.raises(SensitivityError, match="does not complete the event"):
        CarModel(car, event=Event.speed_kmh(300, t_max=20))
    m, _ = linear_model()
    with pytest.raises(SensitivityError, match="threshold_pct"):
        screen(m, threshold_pct=-1)
    with pytest.raises(SensitivityError, match="top_k"):
        screen(m, top_k=9)
    with pytest.raises(SensitivityError, match="derivative"):
        screen(m, derivative="backward")
    with pytest.raises(SensitivityError, match="n_samples"):
        monte_carlo(m, n_samples=3)
    with pytest.raises(SensitivityError, match="nominal value 0"):
        screen(FunctionModel(lambda X: X[:, 0] + 1, ["z"], [0.0]))
    with pytest.raises(SensitivityError, match="out_of_range"):
        screen(car, out_of_range="ignore")
    with pytest.raises(SensitivityError, match=r"physical range of \['eta"):
        screen(car, inputs=["eta", "U"], out_of_range="error")
    with pytest.raises(SensitivityError, match="CarParams"):
        screen(car.params)


def test_out_of_range_backward_option(car):
    r = screen(car, inputs=["eta", "U"], out_of_range="backward")
    e = r.row("eta")
    assert e.derivative == e.derivative_backward and e.outside_range == "+"


def test_racecar_sim_subcommands(capsys):
    from racecar_sim_ros.cli.main import main as cli_main
    assert cli_main(["compare-published", "--inputs", "U,m0,eta,R", "--no-progress"]) == 0
    out = capsys.readouterr().out
    assert "Spearman rank correlation" in out and "kept set overlap" in out
    assert cli_main(["screen", "--inputs", "U,m0", "--budget", "0"]) == 2
    assert "budget total = 0.0" in capsys.readouterr().err


def test_the_screen_settings_of_a_request_are_checked_naming_the_first_wrong_field():
    from racecar_sim_ros.analysis.sensitivity.settings import check_screen_settings

    check_screen_settings("speed_at_t_star", 0.05, 0.10, 0.25)
    for args, field in ((("torque", 0.05, 0.1, 0.25), "torque"), (("energy", 1.5, 0.1, 0.25), "delta = 1.5"),
                        (("energy", 0.05, 3.0, 0.25), "budget"), (("energy", 0.05, 0.1, -1.0), "threshold_pct = -1.0"),
                        (("energy", 0.05, 0.1, math.nan), "threshold_pct = nan")):
        with pytest.raises(SensitivityError, match=field):
            check_screen_settings(*args)
