# Default car: Table 1 of Szántó, Ádámkó, Sziki, Appl. Sci. 2025, 15, 6889 (nominal ± uncertainty).
# Every value carries its unit; conversions (mm, g, mH, mohm, ...) are accepted at load time.
# 'calibration' holds parameters that Table 1 does not give; they were fitted to the published
# results by `racecar_sim calibrate` (see README, 'Calibration'). Table 1 values are never tuned.
name: table1_2025
description: Prototype race car of Szántó et al. 2025 (Table 1)
parameters:
  l_f: {value: 0.735, uncertainty: 0.007, unit: "m"}  # distance of the centre of mass from the front shaft (horizontal)
  l_b: {value: 0.615, uncertainty: 0.030, unit: "m"}  # distance of the centre of mass from the rear shaft (horizontal)
  w: {value: 0.240, uncertainty: 0.012, unit: "m"}  # distance of the centre of mass from the shafts (vertical)
  m0: {value: 247.7, uncertainty: 0.500, unit: "kg"}  # mass of the vehicle body including the driver
  m_f: {value: 8.000, uncertainty: 0.010, unit: "kg"}  # mass of the front wheels with connected rotating parts
  m_b: {value: 16.90, uncertainty: 0.017, unit: "kg"}  # mass of the rear wheels with connected rotating parts
  J_f: {value: 0.182, uncertainty: 0.010, unit: "kg*m^2"}  # moment of inertia of the front wheels with connected rotating parts
  J_b: {value: 0.230, uncertainty: 0.011, unit: "kg*m^2"}  # moment of inertia of the rear wheels with connected rotating parts
  J_r: {value: 0.020, uncertainty: 0.001, unit: "kg*m^2"}  # moment of inertia of the motor rotor
  i12: {value: 4.000, uncertainty: 0.004, unit: "-"}  # chain drive gear ratio z2/z1
  eta: {value: 0.970, uncertainty: 0.020, unit: "-"}  # chain drive efficiency
  R: {value: 0.220, uncertainty: 0.011, unit: "m"}  # effective wheel radius
  C: {value: 0.300, uncertainty: 0.060, unit: "-"}  # drag coefficient
  A: {value: 1.000, uncertainty: 0.100, unit: "m^2"}  # frontal (maximum normal) area
  mu_roll_f: {value: 0.014, uncertainty: 0.001, unit: "-"}  # rolling resistance coefficient front
  mu_roll_b: {value: 0.018, uncertainty: 0.002, unit: "-"}  # rolling resistance coefficient rear
  mu_bearing: {value: 0.002, uncertainty: 0.0002, unit: "-"}  # bearing friction coefficient of the wheel shafts
  d: {value: 0.025, uncertainty: 0.00002, unit: "m"}  # diameter of the wheel shafts
  U: {value: 48.00, uncertainty: 2.400, unit: "V"}  # battery terminal voltage
  U_brush: {value: 1.200, uncertainty: 0.120, unit: "V"}  # brush voltage
  R_r: {value: 0.01, uncertainty: 0.0001, unit: "ohm"}  # rotor winding resistance
  R_s: {value: 0.016, uncertainty: 0.0002, unit: "ohm"}  # stator winding resistance
  R_wire: {value: 0.006, uncertainty: 0.0001, unit: "ohm"}  # resistance of the wires battery to motor
  M_res: {value: 0.600, uncertainty: 0.030, unit: "N*m"}  # bearing and brush friction torque on the rotor
  rho_air: {value: 1.200, uncertainty: 0.024, unit: "kg/m^3"}  # air density
  L_sr: {value: 0.00120, uncertainty: 0.00012, unit: "H"}  # mutual dynamic inductance
  L_s: {value: 0.000340, uncertainty: 0.000034, unit: "H"}  # self dynamic inductance of the stator winding
  L_r: {value: 0.00010, uncertainty: 0.00001, unit: "H"}  # self dynamic inductance of the rotor winding
  mu_s: {value: 0.90, uncertainty: 0.09, unit: "-"}  # static wheel friction factor (moves together with mu_c)
  mu_c: {value: 0.74, uncertainty: 0.074, unit: "-"}  # kinetic wheel friction factor (moves together with mu_s)
calibration:
  # fitted with `racecar_sim calibrate` to the published results (see README, "Calibration"):
  # residuals: i12 opt 0->40 km/h 3.86 (published 4.03), t there 4.60 s (4.64 s),
  # 100 m opt 4.03 (3.871), 100 m loss at 3.0 / 5.0: 0.16 / 0.07 s (about 0.3 s each)
  R_batt: {value: 0.0658, unit: ohm}   # internal resistance of the battery (Thevenin)
  I_max: {value: 235.1, unit: A}       # controller current limit; null = none
model:   # the choices model.md leaves open (these are its defaults)
  eta_scales_rotor_inertia: true   # the chain efficiency also scales the reflected rotor inertia
  drag_height: null                # m above the shaft line; null = the drag acts at the centre of mass
