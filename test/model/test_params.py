"""Car parameters: the shipped Table 1 car, units, and refusal of bad input."""
import csv
import math
from pathlib import Path

import pytest
import yaml

from racecar_sim_ros.model import INPUTS, ParameterError, car_from_dict, car_to_dict, load_car
from racecar_sim_ros.model.params import TABLE1

REPO = Path(__file__).resolve().parents[2]
REF = REPO / "config" / "reference" / "table1_parameters.csv"  # shipped copy of Table 1
SHARED = REPO.parent / "shared" / "reference" / "table1_parameters.csv"  # the project's source, if beside


def test_shipped_reference_tables_are_the_published_ones():
    if not SHARED.exists():
        pytest.skip("shared/reference not beside the repository (CI and developer machines have it)")
    for name in ("table1_parameters.csv", "tableA1_A2.csv", "published_results.csv"):
        assert (REPO / "config" / "reference" / name).read_text() == (SHARED.parent / name).read_text(), name


def default_dict():
    return yaml.safe_load(Path(__file__).resolve().parents[2].joinpath("config", "default_car.yaml").read_text())


def test_default_car_is_table1():
    car = load_car()
    rows = list(csv.DictReader(REF.open()))
    assert [r["symbol"] for r in rows] == list(TABLE1)
    for r in rows:
        assert getattr(car.params, r["symbol"]) == pytest.approx(float(r["nominal"]), rel=1e-12)
        key = "mu_s_mu_c" if r["symbol"] in ("mu_s", "mu_c") else r["symbol"]
        if r["symbol"] != "mu_c":
            assert car.uncertainty[key] == pytest.approx(float(r["uncertainty"]), rel=1e-12)
    assert len(INPUTS) == 29 and set(car.uncertainty) == set(INPUTS)
    assert car.params.R_batt > 0  # calibrated, not in Table 1


def test_units_are_converted_at_the_edge():
    d = default_dict()
    d["parameters"]["R"] = {"value": 220.0, "uncertainty": 11.0, "unit": "mm"}
    d["parameters"]["L_sr"] = {"value": 1.2, "uncertainty": 0.12, "unit": "mH"}
    d["parameters"]["m0"] = {"value": 247700, "unit": "g"}
    car = car_from_dict(d)
    assert car.params.R == pytest.approx(0.22) and car.uncertainty["R"] == pytest.approx(0.011)
    assert car.params.L_sr == pytest.approx(0.0012)
    assert car.params.m0 == pytest.approx(247.7)


def test_model_options_from_yaml():
    d = default_dict()
    assert load_car().params.eta_rotor == 1.0 and load_car().params.drag_at_cog == 1.0
    d["model"] = {"eta_scales_rotor_inertia": False, "drag_height": {"value": 600, "unit": "mm"}}
    p = car_from_dict(d).params
    assert (p.eta_rotor, p.drag_at_cog, p.h_air) == (0.0, 0.0, pytest.approx(0.6))
    assert car_from_dict(car_to_dict(car_from_dict(d))).params == p
    d["model"] = {"eta_scales_rotor_inertia": "yes"}
    with pytest.raises(ParameterError, match="eta_scales_rotor_inertia"):
        car_from_dict(d)
    d["model"] = {"drag_at": 1}
    with pytest.raises(ParameterError, match="unknown model option"):
        car_from_dict(d)


def test_round_trip():
    car = load_car()
    again = car_from_dict(car_to_dict(car))
    assert again.params == car.params
    for k, v in car.uncertainty.items():
        assert again.uncertainty[k] == pytest.approx(v)


@pytest.mark.parametrize("mutate, words", [
    (lambda d: d["parameters"].__setitem__("mass", {"value": 1, "unit": "kg"}), ["unknown parameter", "mass"]),
    (lambda d: d["parameters"].pop("eta"), ["missing", "eta"]),
    (lambda d: d["parameters"]["R"].__setitem__("unit", "kg"), ["R", "'kg'", "allowed"]),
    (lambda d: d["parameters"]["R"].__setitem__("value", "big"), ["R", "'big'", "not a number"]),
    (lambda d: d["parameters"]["m0"].__setitem__("value", -5.0), ["m0", "-5.0", "allowed range"]),
    (lambda d: d["parameters"]["m0"].__setitem__("value", float("nan")), ["m0", "nan"]),
    (lambda d: d["parameters"]["eta"].__setitem__("value", 1.2), ["eta", "1.2", "(0, 1]"]),
    (lambda d: d["parameters"]["mu_c"].__setitem__("value", 0.95), ["mu_c", "0.95", "mu_s"]),
    (lambda d: d["parameters"]["U"].__setitem__("uncertainty", -1), ["U", "uncertainty", "-1"]),
    (lambda d: d.__setitem__("colour", "red"), ["colour", "top-level"]),
    (lambda d: d["calibration"].__setitem__("R_batt", {"value": -0.1, "unit": "ohm"}), ["R_batt", "-0.1"]),
])
def test_bad_car_files_are_refused_with_the_reason(mutate, words):
    d = default_dict()
    mutate(d)
    with pytest.raises(ParameterError) as e:
        car_from_dict(d, source="car.yaml")
    for w in words:
        assert w in str(e.value), str(e.value)


def test_bad_yaml_file(tmp_path):
    p = tmp_path / "car.yaml"
    p.write_text("parameters: [1, 2\n")
    with pytest.raises(ParameterError, match="not valid YAML"):
        load_car(p)
    with pytest.raises(ParameterError, match="cannot read"):
        load_car(tmp_path / "missing.yaml")


def test_params_are_immutable_and_replace_validates():
    p = load_car().params
    with pytest.raises(Exception):
        p.m0 = 1.0
    with pytest.raises(ParameterError, match="unknown parameter"):
        p.replace(mass=3)
    with pytest.raises(ParameterError, match="i12"):
        p.replace(i12=0.0)
    q = p.perturbed("mu_s_mu_c", 1.05)
    assert q.mu_s == pytest.approx(p.mu_s * 1.05) and q.mu_c == pytest.approx(p.mu_c * 1.05)
    assert math.isinf(p.I_max) or p.I_max > 0
