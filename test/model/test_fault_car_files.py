"""Bad car files (issue 16): every one is refused by load_car with ONE ParameterError (a
RacecarError) on one line that starts with the file and names the key, the value and what is
allowed -- never a RecursionError, UnicodeDecodeError, yaml.YAMLError, TypeError or MemoryError,
never a silent drop -- quickly and without reading a huge file; the command line prints it as
``racecar_sim simulate: error: ...`` with exit code 2. YAML 1.2 numbers (2e-5, 1e300) are numbers,
and a car written by dump_car reads back with the same parameters (hypothesis)."""
import math
import re
import time
import tracemalloc
from pathlib import Path

import pytest
import yaml
from hypothesis import HealthCheck, given, settings, strategies as st

from racecar_sim_ros.cli.main import main
from racecar_sim_ros.model import ParameterError, car_from_dict, load_car
from racecar_sim_ros.model.errors import RacecarError
from racecar_sim_ros.model.params import (CAL_SPECS, MAX_DEPTH, MAX_FILE_BYTES, MAX_NODES, PAIR, SPECS, Car,
                                          CarParams, dump_car)

HERE = Path(__file__).resolve().parents[1]  # test/
DEFAULT = (HERE.parent / "config" / "default_car.yaml").read_text()
CORPUS = HERE / "fault_corpus" / "car_files"
CAL = re.compile(r"^calibration:.*\n(?:  .*\n)+", re.M)
MODEL = re.compile(r"^model:.*\n(?:  .*\n)+", re.M)
PARAMS = re.compile(r"^parameters:\n(?:  .*\n)+", re.M)
U = "U: {value: 48.00, uncertainty: 2.400"  # the battery voltage entry of the shipped car
U_ENTRY = 'U: {value: 48.00, uncertainty: 2.400, unit: "V"}'
R_ENTRY = 'R: {value: 0.220, uncertainty: 0.011, unit: "m"}'


def car(*edits) -> str:
    """The shipped car with (old, new) edits (old: text or a compiled pattern), each matching."""
    text = DEFAULT
    for old, new in edits:
        if isinstance(old, re.Pattern):
            text, n = old.subn(new, text, count=1)
        else:
            n = text.count(old)
            text = text.replace(old, new, 1)
        assert n >= 1, old
    return text


#: (id, file content, fragments of the one-line message after the path)
CASES = [
    # reported in issue 16 (the first 9 also through the command line)
    ("value_1e300", car((U, "U: {value: 1e300, uncertainty: 2.4")),
     ["parameters.U = 1e+300 V", "outside the allowed range (0, 10000] V"]),
    ("duplicate_key", car(("  mu_c: {value: 0.74", "  m0: {value: 300, unit: kg}\n  mu_c: {value: 0.74")),
     ["line 37, column 3: duplicate key 'm0' in parameters (first at line 11, again at line 37)",
      "allowed: each key once"]),
    ("calibration_empty_list", car((CAL, "calibration: []\n")),
     ["calibration: [], not a mapping", "allowed: a mapping of R_batt, I_max", "omit 'calibration'"]),
    ("calibration_null", car((CAL, "calibration:\n  # R_batt: {value: 0.0658, unit: ohm}\n")),
     ["calibration: empty (null)", "allowed: a mapping of R_batt, I_max"]),
    ("unit_error", car((R_ENTRY, 'R: {value: 0.220, unit: "kg"}')),
     ["parameters.R: unit 'kg' is not a unit of m", "allowed: m, cm, km, mm"]),
    ("not_utf8", DEFAULT.replace("Szántó", "Sz\xe1nt\xf3").encode("latin-1"),
     ["line 1: byte 0xe1 is not UTF-8 text", "allowed: a YAML text file in UTF-8"]),
    ("nested_in_a_value", car((U, "U: {value: {a: {b: {c: {d: 1}}}}, uncertainty: 2.4")),
     [f"nested deeper than {MAX_DEPTH} levels at parameters.U.value.a.b.c", "a car file has 3"]),
    ("empty_file", "", ["the top level is empty", "allowed: a mapping of name, description, parameters"]),
    ("mixed_type_keys", DEFAULT + "1: 2\ncolour: red\n",
     ["unknown top-level key(s) ['colour', 1]", "allowed: name, description"]),
    # sections: an empty or wrong-typed section is refused, never dropped
    ("calibration_empty_mapping", car((CAL, "calibration: {}\n")), ["calibration: empty ({})", "R_batt, I_max"]),
    ("calibration_list", car((CAL, "calibration:\n  - R_batt\n")), ["calibration: a list (1 item), not a mapping"]),
    ("calibration_string", car((CAL, "calibration: none\n")), ["calibration: 'none', not a mapping", "R_batt"]),
    ("model_empty_list", car((MODEL, "model: []\n")), ["model: [], not a mapping", "eta_scales_rotor_inertia"]),
    ("model_null", car((MODEL, "model:\n")), ["model: empty (null)", "drag_height"]),
    ("parameters_missing", car((PARAMS, "")), ["parameters: missing", "allowed: a mapping of every Table 1 symbol"]),
    ("parameters_empty_list", car((PARAMS, "parameters: []\n")), ["parameters: [], not a mapping", "Table 1 symbol"]),
    ("name_mapping", car(("name: table1_2025", "name: {a: 1}")),
     ["name: a mapping (1 key) is not text", "allowed: a string"]),
    ("description_null", car((re.compile("^description: .*$", re.M), "description:")),
     ["description: null is not text", "allowed: a string"]),
    # the file as a whole
    ("only_a_comment", "# a car\n", ["the top level is empty", "allowed: a mapping of name"]),
    ("top_level_list", "- 1\n- 2\n", ["the top level is a list (2 items)", "allowed: a mapping of name"]),
    ("top_level_text", "just text\n", ["the top level is 'just text'", "allowed: a mapping"]),
    ("not_yaml", "name: x\nparameters: [1, 2\n", ["line 3, column 1: not valid YAML", "expected ',' or ']'"]),
    ("two_documents", DEFAULT + "---\nname: x\n", ["not valid YAML", "single document"]),
    ("nul_bytes", DEFAULT.replace("name: ", "name: \x00\x01", 1),
     ["line 5: character U+0000 is not text", "allowed: a YAML text file"]),
    ("python_tag", "!!python/object/apply:os.system ['echo hi']\n",
     ["tag '!!python/object/apply:os.system' is not allowed", "allowed: plain values"]),
    ("binary_tag", car((U, "U: {value: !!binary aGk=, uncertainty: 2.4")),
     ["tag '!!binary' at parameters.U.value is not allowed"]),
    ("bad_explicit_float", car((U, "U: {value: !!float abc, uncertainty: 2.4")),
     ["'abc' at parameters.U.value is not a number"]),
    ("alias_bomb", "a: &a [x, x, x, x, x, x, x, x]\nb: &b [*a, *a, *a, *a, *a, *a, *a, *a]\nc: [*b, *b, *b]\n",
     ["alias *a at b[0] repeats a whole mapping or list", "allowed: aliases of single values only"]),
    ("too_many_values", "a: [" + "1, " * MAX_NODES + "1]\n",
     [f"more than {MAX_NODES} keys and values at a[", "a car file has about 270"]),
    # values
    ("unit_wrong_dimension", car(('unit: "V"}', 'unit: "mA"}')),
     ["parameters.U: unit 'mA' is not a unit of V", "allowed: V, mV"]),
    ("value_is_a_mapping", car((U, "U: {value: {volts: 48}, uncertainty: 2.4")),
     ["parameters.U: value a mapping (1 key) is not a number", "allowed (0, 10000] V"]),
    ("value_is_a_list", car((U, "U: {value: [48], uncertainty: 2.4")),
     ["parameters.U: value a list (1 item) is not a number", "allowed (0, 10000] V"]),
    ("value_true", car((U, "U: {value: true, uncertainty: 2.4")),
     ["parameters.U: value true is not a number", "allowed (0, 10000] V"]),
    ("value_yes_is_text", car((U, "U: {value: yes, uncertainty: 2.4")), ["parameters.U: value 'yes' is not a number"]),
    ("value_nan", car((U, "U: {value: .nan, uncertainty: 2.4")),
     ["parameters.U: value nan is not a number", "allowed (0, 10000] V"]),
    ("value_inf", car((U, "U: {value: .inf, uncertainty: 2.4")),
     ["parameters.U: value inf is not finite", "allowed (0, 10000] V"]),
    ("value_1e400", car((U, "U: {value: 1e400, uncertainty: 2.4")),
     ["parameters.U: value 1e400 is beyond the range of a float", "allowed (0, 10000] V"]),
    ("value_400_digits", car((U, "U: {value: " + "9" * 400 + ", uncertainty: 2.4")),
     ["parameters.U: value an integer of 400 digits is beyond the range", "allowed (0, 10000] V"]),
    ("value_5000_digits", car((U, "U: {value: " + "9" * 5000 + ", uncertainty: 2.4")),
     ["parameters.U: value 999999999999... (5000 characters) is beyond the range", "allowed (0, 10000] V"]),
    ("value_negative", car(("m0: {value: 247.7", "m0: {value: -5")),
     ["parameters.m0 = -5.0 kg is outside the allowed range (0, 10000] kg"]),
    ("value_missing", car((U, "U: {uncertainty: 2.4")),
     ["parameters.U: no value given", "allowed: {value, uncertainty, unit} with a value in (0, 10000] V"]),
    ("value_null", car((U, "U: {value: null, uncertainty: 2.4")), ["parameters.U: value null is not a number"]),
    ("entry_is_a_list", car((U_ENTRY, "U: [48, V]")),
     ["parameters.U: a list (2 items) is not allowed", "allowed: a mapping {value, uncertainty, unit} or a number"]),
    ("entry_is_text", car((R_ENTRY, "R: 220 mm")),
     ["parameters.R: '220 mm' is not allowed", "or a number in (0, 5] m"]),
    ("unit_is_a_list", car(('unit: "V"}', "unit: [V]}")),
     ["parameters.U: unit a list (1 item) is not a unit", "allowed: V, mV"]),
    ("uncertainty_negative", car((U, "U: {value: 48.0, uncertainty: -2.4")),
     ["parameters.U: uncertainty -2.4 must be a finite number >= 0 (V)"]),
    ("uncertainty_inf", car((U, "U: {value: 48.0, uncertainty: .inf")),
     ["parameters.U: uncertainty inf must be a finite number >= 0 (V)"]),
    ("uncertainty_text", car((U, "U: {value: 48.0, uncertainty: 5%")),
     ["parameters.U: uncertainty '5%' must be a finite number >= 0"]),
    ("I_max_text_inf", car(("I_max: {value: 235.1", "I_max: {value: inf")),
     ["calibration.I_max: value 'inf' is not a number", "allowed (0, inf] A"]),
    ("I_max_misspelt_field", car(("I_max: {value: 235.1", "I_max: {valeu: 235.1")),
     ["calibration.I_max: unknown field(s) ['valeu']", "allowed: value, unit"]),
    ("I_max_no_value", car(("I_max: {value: 235.1, unit: A}", "I_max: {unit: A}")),
     ["calibration.I_max: no value given", "(0, inf] A"]),
    ("R_batt_uncertainty", car(("R_batt: {value: 0.0658,", "R_batt: {value: 0.0658, uncertainty: 0.01,")),
     ["calibration.R_batt: unknown field(s) ['uncertainty']", "allowed: value, unit"]),
    ("R_batt_null", car(("R_batt: {value: 0.0658, unit: ohm}", "R_batt: null")),
     ["calibration.R_batt: value null is not a number", "allowed [0, 1000] ohm"]),
    ("drag_height_text", car(("drag_height: null", "drag_height: high")),
     ["model.drag_height: 'high' is not allowed", "or a number in [0, 10] m"]),
    ("drag_height_extra_field", car(("drag_height: null", "drag_height: {value: 0.6, unit: m, at: cog}")),
     ["model.drag_height: unknown field(s) ['at']", "allowed: value, unit"]),
    ("eta_scales_yes", car(("eta_scales_rotor_inertia: true", "eta_scales_rotor_inertia: yes")),
     ["model.eta_scales_rotor_inertia: value 'yes' is not allowed", "allowed: true or false"]),
    ("mu_c_over_mu_s", car(("mu_c: {value: 0.74", "mu_c: {value: 0.95")), ["mu_c = 0.95 exceeds mu_s = 0.9"]),
]
#: committed files of the corpus: name -> fragments
CORPUS_CASES = {
    "duplicate_key.yaml": ["line 5, column 3: duplicate key 'm0' in parameters (first at line 4, again at line 5)",
                           "allowed: each key once"],
    "deeply_nested.yaml": [f"line 2, column {12 + MAX_DEPTH}: nested deeper than {MAX_DEPTH} levels at "
                           "parameters[0][0][0][0][0]; a car file has 3"],
    "binary_garbage.yaml": ["line 2: byte 0x80 is not UTF-8 text", "allowed: a YAML text file in UTF-8"],
}


def _refusal(path: Path) -> str:
    """The message of the ParameterError load_car raises for ``path``, checked: one line starting
    with the path, within 5 s and 50 MB."""
    tracemalloc.start()
    t0 = time.perf_counter()
    try:
        with pytest.raises(ParameterError) as e:
            load_car(path)
    finally:
        peak = tracemalloc.get_traced_memory()[1]
        tracemalloc.stop()
    assert time.perf_counter() - t0 < 5.0 and peak < 50 * 2 ** 20, (time.perf_counter() - t0, peak)
    msg = str(e.value)
    assert isinstance(e.value, RacecarError) and type(e.value) is ParameterError
    assert msg.startswith(f"{path}: ") and "\n" not in msg, msg
    return msg


def _write(tmp_path: Path, name: str, content) -> Path:
    p = tmp_path / f"{name}.yaml"
    if isinstance(content, bytes):
        p.write_bytes(content)
    else:
        p.write_text(content, encoding="utf-8")
    return p


@pytest.mark.parametrize("name, content, fragments", CASES, ids=[c[0] for c in CASES])
def test_bad_car_file_is_one_parameter_error(name, content, fragments, tmp_path):
    msg = _refusal(_write(tmp_path, name, content))
    for f in fragments:
        assert f in msg, msg


@pytest.mark.parametrize("name", sorted(CORPUS_CASES))
def test_corpus_file_is_one_parameter_error(name):
    msg = _refusal(CORPUS / name)
    for f in CORPUS_CASES[name]:
        assert f in msg, msg


def test_50_mb_file_is_refused_by_its_size_before_reading(tmp_path):
    p = tmp_path / "big_car.yaml"
    with p.open("w") as f:
        for _ in range(50):
            f.write("# x\n" * 2 ** 18)  # 1 MB of comment lines at a time
    assert p.stat().st_size == 50 * 2 ** 20
    t0 = time.perf_counter()
    msg = _refusal(p)
    assert time.perf_counter() - t0 < 0.5, "a 50 MB car file must be refused by its size, not read"
    assert f"the file is {50 * 2 ** 20} bytes (50.0 MB)" in msg and f"at most {MAX_FILE_BYTES} bytes" in msg, msg


def test_size_limit_boundary(tmp_path):
    at_limit = DEFAULT + "#" * (MAX_FILE_BYTES - len(DEFAULT.encode()) - 1) + "\n"
    p = _write(tmp_path, "at_limit", at_limit)
    assert p.stat().st_size == MAX_FILE_BYTES and load_car(p).params == load_car().params
    over = _write(tmp_path, "over", at_limit + "\n")
    assert f"the file is {MAX_FILE_BYTES + 1} bytes" in _refusal(over)


def test_unreadable_paths(tmp_path):
    assert "cannot read the car file: No such file or directory" in _refusal(tmp_path / "no_such_car.yaml")
    assert "cannot read the car file: Is a directory" in _refusal(tmp_path)
    with pytest.raises(ParameterError, match="cannot read the car file"):
        load_car(str(tmp_path / "nul\0byte.yaml"))


def test_yaml_1_2_numbers_are_numbers(tmp_path):
    """2e-5 and 1e300 were text under PyYAML's YAML 1.1 resolver, 010 was 8 (octal), 'no' was false."""
    text = car(("uncertainty: 0.00002", "uncertainty: 2e-5"), ("m_f: {value: 8.000", "m_f: {value: 010"),
               ("C: {value: 0.300", "C: {value: .3"), ("A: {value: 1.000", "A: {value: 1E0"),
               ("L_r: {value: 0.00010", "L_r: {value: 1e-4"), ("I_max: {value: 235.1", "I_max: {value: 2.351e+2"),
               ("name: table1_2025", "name: no"))
    c = load_car(_write(tmp_path, "numbers", text))
    assert c.uncertainty["d"] == 2e-5 and c.name == "no"
    assert c.params == load_car().params.replace(m_f=10.0)


def test_a_missing_calibration_keeps_its_defaults(tmp_path):
    """Omitting the section (not emptying it) keeps what the loader always did: R_batt = 0, no limit."""
    c = load_car(_write(tmp_path, "no_calibration", car((CAL, ""))))
    assert c.params.R_batt == 0.0 and math.isinf(c.params.I_max)
    c = load_car(_write(tmp_path, "no_limit", car(("I_max: {value: 235.1", "I_max: {value: null"))))
    assert math.isinf(c.params.I_max) and c.params.R_batt == 0.0658


@pytest.mark.parametrize("name, content, fragments", CASES[:9], ids=[c[0] for c in CASES[:9]])
def test_simulate_with_a_bad_car_is_one_line_and_exit_2(name, content, fragments, tmp_path, capsys):
    p = _write(tmp_path, name, content)
    assert main(["simulate", "--distance-m", "100", "--car", str(p)]) == 2
    err = capsys.readouterr().err
    lines = [line for line in err.splitlines() if line.strip()]
    assert len(lines) == 1 and lines[0].startswith(f"racecar_sim simulate: error: {p}: "), err
    assert "Traceback" not in err and all(f in lines[0] for f in fragments), err


def test_simulate_with_a_50_mb_car_is_one_line(tmp_path, capsys):
    p = tmp_path / "big.yaml"
    with p.open("wb") as f:
        f.truncate(50 * 2 ** 20)
    assert main(["simulate", "--distance-m", "100", "--car", str(p)]) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"racecar_sim simulate: error: {p}: the file is") and err.count("\n") == 1, err


def _in_range(spec):
    """Floats inside the declared range of ``spec`` (subnormals and extremes included)."""
    return st.floats(min_value=spec.lo, max_value=spec.hi, exclude_min=spec.lo_open, exclude_max=spec.hi_open,
                     allow_nan=False, allow_infinity=math.isinf(spec.hi) and not spec.hi_open)


@st.composite
def cars(draw):
    values = {s.symbol: draw(_in_range(s)) for s in SPECS + CAL_SPECS}
    values["mu_c"] = draw(st.floats(min_value=0.0, max_value=values["mu_s"], exclude_min=True))
    if values["L_s"] + values["L_r"] <= 0.0:
        values["L_r"] = 1e-4
    values["eta_rotor"] = draw(st.sampled_from([0.0, 1.0]))
    if draw(st.booleans()):
        values.update(drag_at_cog=0.0, h_air=draw(st.floats(min_value=0.0, max_value=10.0)))
    inputs = [s.symbol for s in SPECS if s.symbol not in ("mu_s", "mu_c")] + [PAIR]
    unc = draw(st.dictionaries(st.sampled_from(inputs), st.floats(min_value=0.0, allow_nan=False,
                                                                   allow_infinity=False)))
    text = st.text(st.characters(blacklist_categories=("Cs",)), max_size=30)
    return Car(params=CarParams(**values), uncertainty=unc, name=draw(text), description=draw(text))


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(c=cars())
def test_round_trip_through_yaml_text(c, tmp_path):
    """car_to_dict -> YAML text (YAML 1.2 floats, e.g. 2e-05) -> load_car gives the same car."""
    p = tmp_path / "car.yaml"
    p.write_text(dump_car(c), encoding="utf-8")
    again = load_car(p)
    assert again.params == c.params
    assert dict(again.uncertainty) == dict(c.uncertainty)
    assert (again.name, again.description) == (c.name, c.description)


def test_dump_car_writes_yaml_1_2_floats():
    text = dump_car(load_car())
    assert "uncertainty: 2e-05}" in text and "2.0e-05" not in text


_YAMLISH = st.sampled_from(list("{}[],:#&*!|>'\"%@`-?~ \t\n.0123456789eE+") + ["\x00", "\xff", "\u2028"])


@settings(max_examples=200, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(edits=st.lists(st.tuples(st.integers(0, len(DEFAULT)), st.integers(0, 3), st.text(_YAMLISH, max_size=4)),
                      min_size=1, max_size=4))
def test_any_edit_of_the_car_file_loads_or_is_one_parameter_error(edits, tmp_path):
    text = DEFAULT
    for at, cut, insert in edits:
        text = text[:at] + insert + text[at + cut:]
    p = tmp_path / "edited.yaml"
    p.write_text(text, encoding="utf-8")
    try:
        load_car(p)
    except ParameterError as e:
        assert str(e).startswith(f"{p}: ") and "\n" not in str(e), str(e)


@settings(max_examples=100, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(data=st.binary(max_size=512))
def test_any_bytes_are_one_parameter_error(data, tmp_path):
    p = tmp_path / "bytes.yaml"
    p.write_bytes(data)
    try:
        load_car(p)
    except ParameterError as e:
        assert str(e).startswith(f"{p}: ") and "\n" not in str(e), str(e)


_LEAF = st.one_of(st.none(), st.booleans(), st.integers(), st.floats(), st.text(max_size=5),
                  st.sampled_from(["m", "kg", "V", "1", "value", "unit", "uncertainty", "R_batt", "U"]))
_TREE = st.recursive(_LEAF, lambda kids: st.one_of(
    st.lists(kids, max_size=3), st.dictionaries(st.one_of(st.text(max_size=4), st.integers()), kids, max_size=3)),
    max_leaves=10)


@settings(max_examples=200, deadline=None)
@given(section=st.sampled_from(["parameters", "calibration", "model", "name", "description"]), value=_TREE,
       symbol=st.sampled_from(["U", "R", "R_batt", "I_max", "drag_height", "eta_scales_rotor_inertia", None]))
def test_any_value_in_a_section_is_a_car_or_one_parameter_error(section, value, symbol):
    data = yaml.safe_load(DEFAULT)
    if symbol is None or not isinstance(data.get(section), dict):
        data[section] = value
    else:
        data[section][symbol] = value
    try:
        car_from_dict(data, source="car.yaml")
    except ParameterError as e:
        assert str(e).startswith("car.yaml: "), str(e)
