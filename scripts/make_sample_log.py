#!/usr/bin/env python3
"""Generate the SYNTHETIC sample measured-voltage log shipped in data/ (seeded, deterministic).

    python scripts/make_sample_log.py                 # rewrite data/sample_voltage_log.{csv,mcap}
    python scripts/make_sample_log.py --out-dir DIR   # write them somewhere else
    python scripts/make_sample_log.py --check         # regenerate in a temp dir, compare with data/

What it is: the default car (config/default_car.yaml) simulated over the 100 m event
(racecar_sim_ros.model.simulate), with the battery-terminal signals U_batt / I_batt and the speed
v, "measured" by a made-up logger:

* 2 s standing at the line before the launch, and after the finish the driver lifts off
  (current 0) and the car coasts (drag, rolling resistance, rotor friction: a simple coast-down
  outside the model, so that the log does not end at the finish line); 14 s in all at 1 kHz;
* pack-voltage sag the model's Thevenin battery does not have: state of charge
  (SOC_SLOPE_V_PER_AH x charge drawn) and a polarisation branch (R_POL, TAU_POL) that relaxes after
  the finish. The car feels it: the run is simulated with U - R_batt*I_batt - sag as a measured
  supply, iterated to a fixed point, so the log's speed and current belong to its voltage (about
  0.2 s slower over 100 m than the battery model alone);
* an NI 9239-like channel ``ai0`` (24 bit, +-10.52 V) behind a nominal 1:10 divider with a gain
  and an offset error, white noise; logged is the ADC input in volts (import with scale 10);
* a hall current sensor (noise, offset) in A; a wheel-speed sensor in km/h updated at 100 Hz;
* logger faults: single NaN samples, a 5-sample overrun (voltage and current NaN), a 40 ms gap
  (rows missing) and a handful of spikes to the ADC's negative rail (-105.2 V after the divider).

The CSV is what such a logger writes; the MCAP is that CSV imported with
racecar_sim_ros.logs.logimport (the same path a team's own file takes), with ``bad_samples="keep"``
so that a replay shows the filter node its rejection work, and labelled synthetic (a
/racecar/log_info message and an MCAP metadata record carrying the ground truth below).
"""
from __future__ import annotations

import argparse
import filecmp
import math
import sys
import tempfile
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
if str(REPO) not in sys.path:
    sys.path.insert(0, str(REPO))

from racecar_sim_ros.model import Event, MeasuredVoltage, load_car, simulate  # noqa: E402
from racecar_sim_ros.logs.logimport import ImportOptions, LogMapping, import_log  # noqa: E402

CSV_NAME = "sample_voltage_log.csv"
MCAP_NAME = "sample_voltage_log.mcap"
SEED = 20250614
FS_HZ = 1000.0  # logger sample rate
PRE_S = 2.0  # standing before the launch
TOTAL_S = 14.0  # length of the log
RECORD_DT_S = 1e-3  # simulation output interval
# pack (not in the model): polarisation R_POL with time constant TAU_POL, and OCV drop per Ah drawn
R_POL_OHM = 0.012
TAU_POL_S = 4.0
SOC_SLOPE_V_PER_AH = 4.0
SAG_ITERATIONS = 60  # fixed number (deterministic), under-relaxed: the battery loop gain is > 1
SAG_RELAXATION = 0.4
# voltage channel: nominal 1:10 divider, actual ratio 10 * (1 + GAIN_ERR); ADC offset; noise at the pack side
DIVIDER = 10.0
GAIN_ERR = 0.0015
ADC_OFFSET_V = 0.8e-3  # at the ADC input (8 mV at the pack side)
NOISE_V_RMS = 0.035  # pack side
ADC_RANGE_V = 10.52  # NI 9239: +-10 V nominal, +-10.52 V measurement range
ADC_BITS = 24
# current sensor (A) and wheel-speed sensor (km/h)
I_NOISE_A = 0.4
I_OFFSET_A = 0.25
V_NOISE_KMH = 0.15
V_UPDATE_HZ = 100.0
# faults (times in s of the log)
NAN_AT_S = (3.217, 5.9, 11.402)
OVERRUN_AT_S = 4.6  # 5 samples, voltage and current NaN
OVERRUN_N = 5
GAP_AT_S, GAP_S = 7.3, 0.040
SPIKES_AT_S = (2.351, 2.77, 3.9, 6.05, 9.125)

DESCRIPTION = ("SYNTHETIC measured-voltage log, not a measurement: the default car (Table 1, calibrated "
               "R_batt/I_max) simulated over 100 m by racecar_sim_ros, with made-up logger effects "
               "(scripts/make_sample_log.py)")


def coast(v0: float, p, n: int, dt: float) -> np.ndarray:
    """Speed while coasting after the finish (no drive): drag, rolling resistance, rotor friction."""
    g = 9.81
    l = p.l_f + p.l_b
    m_eff = p.m0 + p.m_f + p.m_b + (p.J_f + p.J_b + p.eta * p.i12 ** 2 * p.J_r) / p.R ** 2
    f_roll = (p.mu_roll_f * (p.m0 * g * p.l_b / l + p.m_f * g) + p.mu_roll_b * (p.m0 * g * p.l_f / l + p.m_b * g))
    f_res = p.i12 * p.M_res / p.R
    out = np.empty(n)
    v = v0
    for k in range(n):
        v = max(0.0, v - dt * (0.5 * p.rho_air * p.C * p.A * v * v + f_roll + f_res) / m_eff)
        out[k] = v
    return out


def pack_sag(i: np.ndarray, dt: float) -> np.ndarray:
    """Voltage the pack loses beyond the model's R_batt drop: state of charge plus polarisation (V, >= 0)."""
    q_ah = np.cumsum(i) * dt / 3600.0
    a = math.exp(-dt / TAU_POL_S)
    v_pol = np.empty(i.size)
    acc = 0.0
    for k in range(i.size):
        acc = a * acc + (1.0 - a) * R_POL_OHM * i[k]
        v_pol[k] = acc
    return SOC_SLOPE_V_PER_AH * q_ah + v_pol


def true_signals():
    """Battery voltage (with sag), battery current and speed on the logger's time grid (no logger effects).

    The car feels the sag: the run is simulated with the battery voltage as a measured supply,
    U(t) = U - R_batt * I_batt(t) - sag(t), solved as a fixed point (under-relaxed iteration,
    SAG_ITERATIONS simulations; the first uses the model's own Thevenin battery)."""
    car = load_car()
    p = car.params
    dt = 1.0 / FS_HZ
    tg = np.arange(int(round((TOTAL_S - PRE_S) * FS_HZ)) + 1) * dt  # supply grid, t = 0 at the launch

    def current(r):
        i = np.interp(tg, r["t"], r["I_batt"])
        i[tg > r.event_time] = 0.0  # the driver lifts off at the finish
        return i

    r = simulate(p, Event.distance(100), record_dt=RECORD_DT_S)
    u_sup = p.U - p.R_batt * current(r)
    residual = math.inf
    for _ in range(SAG_ITERATIONS):
        r = simulate(p, Event.distance(100), supply=MeasuredVoltage(tg, u_sup), record_dt=RECORD_DT_S)
        i_run = current(r)
        target = p.U - p.R_batt * i_run - pack_sag(i_run, dt)
        residual = float(np.max(np.abs(target - u_sup)))
        u_sup = u_sup + SAG_RELAXATION * (target - u_sup)
    if not r.reached or residual > 0.01:
        raise SystemExit(f"make_sample_log: no consistent run with the sag ({r.reason}; residual {residual:.3g} V)")
    n = int(round(TOTAL_S * FS_HZ))
    t = np.arange(n) / FS_HZ
    tr = t - PRE_S
    st = r["t"]
    run = (tr >= 0) & (tr <= r.event_time)
    after = tr > r.event_time
    i = np.zeros(n)
    v = np.zeros(n)
    i[run] = np.interp(tr[run], st, r["I_batt"])
    v[run] = np.interp(tr[run], st, r["v"])
    v_end = float(np.interp(r.event_time, st, r["v"]))
    v[after] = coast(v_end, p, int(after.sum()), dt)
    sag = pack_sag(i, dt)
    u = p.U - p.R_batt * i - sag  # standing and coasting: I = 0, open circuit minus the sag
    u[run] = np.interp(tr[run], st, r["U_batt"])  # = the supply the run was simulated with
    return car, r, t, u, i, v, sag, residual


def logger(t, u, i, v):
    """What the logger writes: rows (t, ai0 [V at the ADC], current [A], wheel speed [km/h]) with its faults."""
    rng = np.random.default_rng(SEED)
    n = t.size
    lsb = 2 * ADC_RANGE_V / 2 ** ADC_BITS
    adc = (u + NOISE_V_RMS * rng.standard_normal(n)) / (DIVIDER * (1 + GAIN_ERR)) + ADC_OFFSET_V
    adc = np.clip(np.round(adc / lsb) * lsb, -ADC_RANGE_V, ADC_RANGE_V - lsb)
    cur = i + I_OFFSET_A + I_NOISE_A * rng.standard_normal(n)
    hold = max(1, int(round(FS_HZ / V_UPDATE_HZ)))
    kmh = v * 3.6 + V_NOISE_KMH * rng.standard_normal(n)
    kmh = np.repeat(kmh[::hold], hold)[:n]  # the sensor updates at V_UPDATE_HZ, the logger holds it
    kmh = np.maximum(kmh, 0.0)
    k = lambda ts: int(round(ts * FS_HZ))  # noqa: E731
    for ts in NAN_AT_S:
        adc[k(ts)] = np.nan
    a = k(OVERRUN_AT_S)
    adc[a:a + OVERRUN_N] = np.nan
    cur[a:a + OVERRUN_N] = np.nan
    for ts in SPIKES_AT_S:
        adc[k(ts)] = -ADC_RANGE_V
    keep = np.ones(n, dtype=bool)
    g = k(GAP_AT_S)
    keep[g:g + int(round(GAP_S * FS_HZ))] = False
    return t[keep], adc[keep], cur[keep], kmh[keep]


def write_csv(path: Path, t, adc, cur, kmh) -> None:
    def f(x, fmt):
        return "NaN" if not np.isfinite(x) else fmt % x

    lines = [f"# {DESCRIPTION}",
             f"# logger: ai0 = battery voltage behind a 1:{DIVIDER:g} divider (V at the ADC input, import with "
             "voltage scale 10); current: hall sensor, positive when discharging; wheel speed in km/h",
             "time [s],ai0 [V],current [A],wheel speed [km/h]"]
    for k in range(t.size):
        lines.append(f"{t[k]:.3f},{f(adc[k], '%.7f')},{f(cur[k], '%.2f')},{f(kmh[k], '%.2f')}")
    path.write_text("\n".join(lines) + "\n")


def generate(out_dir: str | Path) -> dict:
    """Write the CSV and the MCAP into out_dir; returns the import summary and the ground truth."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    car, r, t, u, i, v, sag, residual = true_signals()
    tl, adc, cur, kmh = logger(t, u, i, v)
    csv_path = out / CSV_NAME
    write_csv(csv_path, tl, adc, cur, kmh)
    truth = {"car": car.name, "event": "100 m", "event_time_s": round(r.event_time, 6), "launch_at_s": PRE_S,
             "R_batt_ohm": car.params.R_batt, "I_max_A": car.params.I_max, "U_ocv_V": car.params.U,
             "sag": {"fixed_point_residual_below_V": 10.0 ** math.ceil(math.log10(max(residual, 1e-12))), "R_pol_ohm": R_POL_OHM, "tau_pol_s": TAU_POL_S, "soc_slope_V_per_Ah": SOC_SLOPE_V_PER_AH,
                     "at_finish_V": round(float(np.interp(PRE_S + r.event_time, t, sag)), 4)},
             "voltage_channel": {"divider": DIVIDER, "gain_error_rel": GAIN_ERR, "adc_offset_V": ADC_OFFSET_V,
                                 "noise_V_rms": NOISE_V_RMS, "adc_bits": ADC_BITS, "adc_range_V": ADC_RANGE_V},
             "current_sensor": {"noise_A_rms": I_NOISE_A, "offset_A": I_OFFSET_A},
             "speed_sensor": {"noise_kmh_rms": V_NOISE_KMH, "update_hz": V_UPDATE_HZ},
             "faults": {"nan_at_s": list(NAN_AT_S), "overrun_at_s": OVERRUN_AT_S, "overrun_samples": OVERRUN_N,
                        "gap_at_s": GAP_AT_S, "gap_s": GAP_S, "spikes_at_s": list(SPIKES_AT_S),
                        "spike_value_V": round(-ADC_RANGE_V * DIVIDER, 6)},
             "seed": SEED}
    info = {"synthetic": True, "description": DESCRIPTION, "generator": "scripts/make_sample_log.py",
            "truth": truth}
    summary = import_log(csv_path, out / MCAP_NAME, mapping=LogMapping(voltage="ai0", voltage_scale=DIVIDER),
                         options=ImportOptions(bad_samples="keep"), info=info)
    return {"summary": summary, "truth": truth, "csv": csv_path, "mcap": out / MCAP_NAME}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--out-dir", default=str(REPO / "data"), help="where to write (default: data/)")
    ap.add_argument("--check", action="store_true",
                    help="regenerate in a temp dir and compare byte for byte with --out-dir")
    a = ap.parse_args(argv)
    if a.check:
        ref = Path(a.out_dir)
        with tempfile.TemporaryDirectory() as tmp:
            g = generate(tmp)
            same = {name: (ref / name).is_file() and filecmp.cmp(g[key], ref / name, shallow=False)
                    for key, name in (("csv", CSV_NAME), ("mcap", MCAP_NAME))}
        for name, ok in same.items():
            print(f"{ref / name}: {'identical' if ok else 'DIFFERENT from a fresh generation'}")
        return 0 if all(same.values()) else 1
    g = generate(a.out_dir)
    print(g["summary"].summary())
    for key in ("csv", "mcap"):
        print(f"wrote {g[key]} ({g[key].stat().st_size / 1024:.0f} KiB)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
