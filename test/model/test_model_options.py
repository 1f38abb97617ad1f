"""The model options of model/structure.py (issue 15): off = today's model bit for bit, on = a
different, energy-conserving model that agrees with the independent solve_ivp implementation,
and a ``model:`` key of the car file that round-trips and refuses bad values with one error."""
import math
import sys
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings, strategies as st
from scipy.integrate import quad

from racecar_sim_ros.model import DEFAULT_DT, Event, ParameterError, energy_balance, load_car, simulate
from racecar_sim_ros.model import rhs
from racecar_sim_ros.model import structure as S
from racecar_sim_ros.model.params import ALL_SPECS, car_from_dict, dump_car

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "bench"))
from reference_ivp import ReferenceModel  # noqa: E402

CAR = load_car().params
DEFAULT = (Path(__file__).resolve().parents[2] / "config" / "default_car.yaml").read_text()
E40, E100 = Event.speed_kmh(40), Event.distance(100)
#: every choice that is not the model.md one, as (option key, choice name)
ON = [(o.key, c.name) for o in S.OPTIONS for c in o.choices[1:]]


def _same(a, b):
    assert a.event_time == b.event_time and a.code == b.code and a.n_switches == b.n_switches
    assert a.final_state == b.final_state
    for k in a.signals:
        assert np.array_equal(a.signals[k], b.signals[k]), k


def _with_model_keys(tmp_path, keys: dict, calibration: dict | None = None) -> Path:
    """The shipped car file with keys added to its model: (and calibration:) section."""
    text = DEFAULT.replace("model:   #", "model:\n" + "".join(f"  {k}: {v}\n" for k, v in keys.items()) + "  #", 1)
    if calibration:
        text = text.replace("calibration:\n", "calibration:\n" + "".join(
            f"  {k}: {{value: {v}, unit: {ALL_SPECS[k].unit}}}\n" for k, v in calibration.items()), 1)
    p = tmp_path / "car.yaml"
    p.write_text(text)
    return p


def test_structure_api():
    assert [o.key for o in S.OPTIONS] == ["brush", "saturation", "battery", "launch", "tyre"]
    assert S.structure_of(CAR) == {o.key: o.choices[0].name for o in S.OPTIONS}
    assert S.free_params({}) == S.BASE_FREE
    p = S.with_structure(CAR, {"saturation": "froelich"}, {"I_sat": 150.0, "R_batt": 0.05})
    assert S.structure_of(p)["saturation"] == "froelich" and p.I_sat == 150.0 and p.R_batt == 0.05
    assert [f.name for f in S.free_params(S.structure_of(p))] == ["R_batt", "I_max", "I_sat"]
    for o in S.OPTIONS:
        assert o.choices[0].flag == 0.0 and o.choices[0].free == ()
        for c in o.choices:
            for f in c.free:
                assert f.lo <= f.default <= f.hi and f.unit and f.doc
    with pytest.raises(ParameterError, match="I_brush.*not of this structure"):
        S.with_structure(CAR, {"saturation": "froelich"}, {"I_brush": 5.0})
    with pytest.raises(ParameterError, match="'gears' unknown; allowed: brush, saturation"):
        S.with_structure(CAR, {"gears": "none"})


@pytest.mark.parametrize("key", [o.key for o in S.OPTIONS])
def test_each_option_off_is_todays_model_bit_for_bit(key, tmp_path):
    off = S.option(key).choices[0].name
    from_yaml = load_car(_with_model_keys(tmp_path, {key: off})).params
    assert from_yaml == CAR and S.with_structure(CAR, {key: off}) == CAR
    for ev in (E40, E100):
        _same(simulate(from_yaml, ev), simulate(CAR, ev))


@pytest.mark.parametrize("key, name", ON)
def test_each_option_on_changes_the_result(key, name):
    p = S.with_structure(CAR, {key: name})
    t0, t1 = simulate(CAR, E40).event_time, simulate(p, E40).event_time
    print(key, name, t0, t1)
    assert abs(t1 - t0) > 1e-6
    # at the far end of its study range each free parameter moves the result clearly
    for f in S.option(key).choice(name).free:
        far = S.with_structure(CAR, {key: name}, {f.name: f.lo if abs(f.lo - f.default) > abs(f.hi - f.default)
                                                  else f.hi})
        assert abs(simulate(far, E40).event_time - t1) > 1e-3, f.name


@pytest.mark.parametrize("key, name", ON)
def test_yaml_key_round_trips(key, name, tmp_path):
    free = {f.name: f.lo for f in S.option(key).choice(name).free}
    car = load_car(_with_model_keys(tmp_path, {key: name}, free))
    assert S.structure_of(car.params)[key] == name
    assert all(getattr(car.params, k) == v for k, v in free.items())
    (tmp_path / "again.yaml").write_text(dump_car(car))
    again = load_car(tmp_path / "again.yaml")
    assert again.params == car.params
    assert S.structure_of(again.params) == S.structure_of(car.params)


@pytest.mark.parametrize("key, value, shown", [("brush", "quadratic", "'quadratic'"), ("saturation", 1, "1"),
                                               ("battery", None, "null"), ("launch", True, "true"),
                                               ("tyre", "pacejka", "'pacejka'"),
                                               ("tyre_model", "x", None)])
def test_bad_model_key_is_one_parameter_error(key, value, shown, tmp_path):
    import yaml
    data = yaml.safe_load(DEFAULT)
    data["model"][key] = value
    with pytest.raises(ParameterError) as e:
        car_from_dict(data, source="car.yaml")
    msg = str(e.value)
    assert msg.startswith("car.yaml: ") and "\n" not in msg, msg
    if shown is None:  # not an option key
        assert "unknown model option" in msg and "brush (constant | saturating | linear)" in msg, msg
        return
    names = [c.name for c in S.option(key).choices]
    assert f"model.{key}: value {shown} is not allowed" in msg and ", ".join(names) in msg, msg


def test_free_parameter_out_of_range_is_refused(tmp_path):
    with pytest.raises(ParameterError, match=r"calibration.I_sat = -5.0 A is outside the allowed range"):
        load_car(_with_model_keys(tmp_path, {"saturation": "froelich"}, {"I_sat": -5.0}))


def test_saturation_flux_inductance_and_energy_agree():
    """torque and back-EMF from one flux; L_d = dpsi/dI; W = integral of i dpsi (closed forms)."""
    for name in ("froelich", "tanh"):
        p = S.with_structure(CAR, {"saturation": name}).as_array()
        for I in (0.0, 1.0, 80.0, 235.1, 900.0):
            phi, dphi = rhs.field_flux(p, I)
            h = 1e-4
            assert dphi == pytest.approx((rhs.field_flux(p, I + h)[0] - rhs.field_flux(p, I)[0]) / h,
                                         rel=1e-4, abs=1e-6)
            assert phi <= I + 1e-12 and 0 < dphi <= 1.0
            W = quad(lambda i: i * rhs.dynamic_inductance(p, i), 0.0, I, epsabs=1e-14, epsrel=1e-12)[0]
            assert rhs.magnetic_energy(p, I) == pytest.approx(W, rel=1e-9, abs=1e-15)
        # unsaturated at small currents, the model.md motor as I_sat grows
        big = S.with_structure(CAR, {"saturation": name}, {"I_sat": 1e5}).as_array()
        assert rhs.field_flux(big, 200.0)[0] == pytest.approx(200.0, rel=3e-3)


@pytest.mark.parametrize("structure", [{"brush": "saturating"}, {"brush": "linear"}, {"saturation": "froelich"},
                                       {"saturation": "tanh"}, {"battery": "terminal"}, {"launch": "current_ramp"},
                                       {"launch": "throttle_ramp"}, {"tyre": "slip_curve"},
                                       {"brush": "linear", "saturation": "froelich", "launch": "current_ramp"},
                                       {"tyre": "slip_curve", "saturation": "froelich", "launch": "throttle_ramp"}])
def test_options_keep_the_energy_balance(structure):
    p = S.with_structure(CAR, structure)
    for ev in (E40, E100):
        r = simulate(p, ev)
        b = energy_balance(r, p)
        print(structure, ev.kind, r.event_time, b["relative_error"])
        assert r.reached and b["supply"] > 1e3 and abs(b["relative_error"]) < 0.005
        assert b["E_brush"] > 0 and b["E_ohmic"] > 0 and b["E_slip"] >= -1e-9
        assert b["magnetic"] == pytest.approx(float(rhs.magnetic_energy(p.as_array(), r.final_state["I"])))


@pytest.mark.parametrize("structure, changes", [
    ({"brush": "saturating"}, {"I_brush": 100.0}), ({"brush": "linear"}, {}),
    ({"saturation": "froelich"}, {}), ({"saturation": "tanh"}, {"I_sat": 120.0}),
    ({"battery": "terminal"}, {}), ({"launch": "current_ramp"}, {}),
    # the limit ramps all the way (dt: exp4 at 20 ms is 2.1e-5 s off here, as 1.6e-5 s for the default car)
    ({"launch": "current_ramp"}, {"I_ramp": 300.0, "I_max": math.inf, "dt": 5e-3}),
    ({"launch": "throttle_ramp"}, {}),  # (steps land on the ramp's end, rhs.next_kink)
    ({"launch": "throttle_ramp"}, {"method": "rk4", "dt": 2e-3}),
    ({"saturation": "froelich", "brush": "linear"}, {"R_batt": 0.02, "I_max": math.inf}),  # violent: slips
    # the slip curve (exp4 at 20 ms: 1.1e-4 s off, order ~2 from 10 ms down; classical RK4 keeps its
    # stability bound 1.5/lam of the wheels' slip rates)
    ({"tyre": "slip_curve"}, {"dt": 2e-3}), ({"tyre": "slip_curve"}, {"method": "rk4"}),
    ({"tyre": "slip_curve"}, {"slip_stiffness": 5.0, "R_batt": 0.02, "I_max": math.inf, "dt": 2e-3}),  # spins
])
def test_options_agree_with_independent_solve_ivp_implementation(structure, changes):
    changes = dict(changes)
    method = changes.pop("method", "exp4")
    dt = changes.pop("dt", DEFAULT_DT)
    p = S.with_structure(CAR, structure, changes)
    ref = ReferenceModel(p)
    for ev, kind in ((E40, "speed"), (E100, "distance")):
        t_ref, _, nsw = ref.run(kind, ev.target)
        r = simulate(p, ev, method=method, dt=dt)
        print(structure, kind, t_ref, r.event_time, nsw, r.n_switches)
        assert r.event_time == pytest.approx(t_ref, abs=2e-5)
        assert r.n_switches == nsw


_FREE = [(o.key, c.name, f) for o in S.OPTIONS[:2] for c in o.choices[1:] for f in c.free]


@settings(max_examples=12, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(pick=st.sampled_from(_FREE), u=st.floats(0.0, 1.0), i12=st.floats(3.0, 5.0))
def test_brush_and_saturation_keep_the_balance_over_their_ranges(pick, u, i12):
    key, name, f = pick
    value = math.exp(math.log(f.lo) + u * (math.log(f.hi) - math.log(f.lo)))  # log-uniform in the range
    p = S.with_structure(CAR, {key: name}, {f.name: value}).replace(i12=i12)
    r = simulate(p, E100)
    assert r.reached and abs(energy_balance(r, p)["relative_error"]) < 0.005


def test_slip_curve_shape_and_slip_loss():
    """mu(kappa): slope slip_stiffness at 0, peak mu_s, mu_c at large slip, odd; the run's slip loss is
    F*(omega*R - v) >= 0 on both axles and the wheels turn faster (rear) / slower (front) than v/R."""
    p = S.with_structure(CAR, {"tyre": "slip_curve"}).as_array()
    mu, dmu = rhs.tyre_curve(p, 0.0)
    assert mu == 0.0 and dmu == pytest.approx(CAR.slip_stiffness)
    ks = np.linspace(0.0, 5.0, 20001)
    mus = np.array([rhs.tyre_curve(p, k)[0] for k in ks])
    assert mus.max() == pytest.approx(CAR.mu_s, rel=1e-6) and 0.05 < ks[mus.argmax()] < 0.3
    assert rhs.tyre_curve(p, 1e6)[0] == pytest.approx(CAR.mu_c, rel=1e-4)
    assert rhs.tyre_curve(p, -0.1)[0] == -rhs.tyre_curve(p, 0.1)[0]
    h = 1e-7
    assert rhs.tyre_curve(p, 0.2)[1] == pytest.approx((rhs.tyre_curve(p, 0.2 + h)[0] - rhs.tyre_curve(p, 0.2)[0]) / h,
                                                      rel=1e-5)
    car = S.with_structure(CAR, {"tyre": "slip_curve"})
    r = simulate(car, E100)
    assert r.n_switches == 2  # the current limiter's only: no grip/slide switches
    assert np.all(r["slip_b"][1:] > 0) and np.all(r["slip_f"][1:] <= 0)
    assert np.all(r["F_tb"][1:] * r["slip_b"][1:] >= 0) and np.all(r["F_tf"] * r["slip_f"] >= 0)
    assert energy_balance(r, car)["E_slip"] > 100.0
