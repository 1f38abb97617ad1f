"""The generated interfaces of racecar_sim_interfaces import and carry the documented fields."""
import array
import math
import re
from pathlib import Path

import pytest

from conftest import REPO_ROOT, require_rclpy

require_rclpy()

from racecar_sim_interfaces.msg import (  # noqa: E402
    OptimizerProgress, SensitivityReport, VehicleState, VoltageEstimate, VoltageSamples)
from racecar_sim_interfaces.srv import OptimizeGearRatio, RunFilter  # noqa: E402

MSG_DIR = REPO_ROOT / 'msg_defs'

VEHICLE_STATE_FIELDS = {
    'header': 'std_msgs/Header',
    **{f: 'double' for f in (
        't s v a omega_f omega_b alpha_f alpha_b f_tf f_tb f_nf f_nb t_f t_b n_f n_b '
        'm_roll_f m_roll_b m_bear_f m_bear_b slip_f slip_b f_air current m_motor omega_motor '
        'e_cons u_term').split()},
    'sliding_f': 'boolean', 'sliding_b': 'boolean',
}


def test_vehicle_state_fields():
    assert VehicleState.get_fields_and_field_types() == VEHICLE_STATE_FIELDS


def test_voltage_samples_fields():
    assert VoltageSamples.get_fields_and_field_types() == {
        'header': 'std_msgs/Header', 'sequence': 'uint64', 'channel': 'string',
        'sample_period': 'double', 'unit': 'string', 'samples': 'sequence<float>'}
    m = VoltageSamples(samples=[1.0, float('nan'), 3.5])
    assert isinstance(m.samples, array.array) and m.samples.typecode == 'f'
    assert math.isnan(m.samples[1])


def test_voltage_estimate_fields():
    fields = VoltageEstimate.get_fields_and_field_types()
    assert fields['voltage'] == fields['uncertainty'] == fields['window'] == 'double'
    for k in ('accepted', 'rejected_nan', 'rejected_range', 'rejected_order',
              'rejected_duplicate'):
        assert fields[f'samples_{k}'] == 'uint64'
    assert fields['source'] == 'string'


def test_sensitivity_report_fields():
    f = SensitivityReport.get_fields_and_field_types()
    for name in ('inputs', 'kept', 'flagged_nonlinear'):
        assert f[name] == 'sequence<string>'
    for name in ('a1_pct', 'a2_pct', 'derivative', 'uncertainty', 'contribution',
                 'band_t', 'band_v', 'band_dv'):
        assert f[name] == 'sequence<double>'
    assert f['within_allowed'] == 'sequence<boolean>'
    for name in ('y0', 'delta', 'budget_total', 'budget_per_input', 'delta_y', 'voltage',
                 'voltage_uncertainty', 'spearman_vs_published'):
        assert f[name] == 'double'
    assert f['voltage_source'] == f['output_name'] == f['output_unit'] == 'string'


def test_optimizer_progress_fields():
    f = OptimizerProgress.get_fields_and_field_types()
    assert f['request_id'] == 'uint64' and f['evaluations'] == 'uint32'
    assert f['method'] == 'string' and f['fraction'] == 'double'


def test_optimize_gear_ratio_service():
    req = OptimizeGearRatio.Request.get_fields_and_field_types()
    assert req == {
        'task': 'string', 'target': 'double', 'lower': 'double', 'upper': 'double',
        'method': 'string', 'z1_min': 'uint16', 'z1_max': 'uint16', 'z2_min': 'uint16',
        'z2_max': 'uint16', 'use_measured_voltage': 'boolean', 'seed': 'uint32',
        'tolerance': 'double', 'track': 'string', 'laps': 'uint16', 'time_limit_s': 'double',
        'driver': 'string', 'v_lo_kmh': 'double', 'v_hi_kmh': 'double'}
    res = OptimizeGearRatio.Response.get_fields_and_field_types()
    assert res['success'] == 'boolean' and res['message'] == 'string'
    for name in ('optimum_ratio', 'objective_at_optimum', 'objective_at_present',
                 'present_ratio', 'gain', 'wall_time', 'time_s', 'energy_j', 'v_lo_kmh', 'v_hi_kmh'):
        assert res[name] == 'double'
    assert res['z1'] == res['z2'] == 'uint16' and res['evaluations'] == 'uint32'
    # range checks of the generated code (on in tests: ROS_PYTHON_CHECK_FIELDS=1, see conftest)
    with pytest.raises(AssertionError):
        OptimizeGearRatio.Request(check_fields=True, z1_min=70000)
    with pytest.raises(AssertionError):
        OptimizeGearRatio.Request().z1_min = 70000


def test_run_filter_service():
    req = RunFilter.Request.get_fields_and_field_types()
    assert req == {'output': 'string', 'delta': 'double', 'budget_total': 'double',
                   'threshold_pct': 'double', 'use_measured_voltage': 'boolean'}
    res = RunFilter.Response.get_fields_and_field_types()
    assert res == {'success': 'boolean', 'message': 'string',
                   'report': 'racecar_sim_interfaces/SensitivityReport'}
    assert isinstance(RunFilter.Response().report, SensitivityReport)


def _definition_lines(path):
    for lineno, line in enumerate(path.read_text().splitlines(), 1):
        code = line.split('#', 1)[0].strip()
        if code and code != '---':
            yield lineno, line, code


@pytest.mark.parametrize('path', sorted(MSG_DIR.glob('msg/*.msg')) + sorted(MSG_DIR.glob('srv/*.srv')),
                         ids=lambda p: p.name)
def test_every_field_has_a_unit_comment(path):
    """Convention: every field line ends with a comment that starts with its unit in brackets."""
    bad = [f'{path.name}:{n}: {line}' for n, line, code in _definition_lines(path)
           if not re.search(r'#\s*\[[^\]]+\]', line) and not code.startswith('std_msgs/Header')]
    assert not bad, 'fields without a [unit] comment:\n' + '\n'.join(bad)


def test_every_service_response_has_success_and_message():
    for path in sorted(MSG_DIR.glob('srv/*.srv')):
        response = path.read_text().split('\n---\n', 1)[1]
        codes = [line.split('#', 1)[0].split() for line in response.splitlines()]
        assert ['bool', 'success'] in codes and ['string', 'message'] in codes, path.name


def test_all_interface_files_are_generated():
    """Every .msg/.srv in msg_defs is listed in CMakeLists.txt and importable."""
    import importlib
    cmake = (MSG_DIR / 'CMakeLists.txt').read_text()
    for path in sorted(MSG_DIR.glob('msg/*.msg')) + sorted(MSG_DIR.glob('srv/*.srv')):
        rel = f'{path.parent.name}/{path.name}'
        assert f'"{rel}"' in cmake, f'{rel} not in rosidl_generate_interfaces'
        mod = importlib.import_module(f'racecar_sim_interfaces.{path.parent.name}')
        assert hasattr(mod, path.stem), f'{path.stem} not generated'
