# Defaults of the optimiser (racecar_sim_ros.analysis.optimize; `racecar_sim optimize`, optimizer_node).
# SI units unless a unit is given. Edit the design ranges below for your car: they are examples,
# not values from the papers (the papers only fix the gear-ratio bounds 3..5 and the start 3.5).

gear_ratio:
  bounds: [3.0, 5.0]      # [-] i12 search interval (published simulannealbnd run: 3..5)
  tolerance: 1.0e-4       # [-] exact search: final bracket width in i12
  grid_points: 21         # [-] exact search: points of the first (batched) grid over the bounds
  candidates: 2           # [-] exact search: local minima of the grid refined (jumps from grip/slide)

annealing:                # scipy.optimize.dual_annealing, set up like MATLAB simulannealbnd
  seed: 0
  x0: 3.5                 # [-] start (published run: 3.5)
  maxiter: 1000           # scipy's global iterations (2 evaluations each in 1-D)
  max_evaluations: 3000   # per parameter (simulannealbnd MaxFunctionEvaluations = 3000*nvars)
  stall_evaluations: null # per parameter; simulannealbnd StallIterLimit = 500*nvars (null = off: scipy maxiter decides)
  function_tolerance: 1.0e-6
  local_search: false     # simulannealbnd has no hybrid local search by default

sprocket:
  z1: [10, 16]            # [teeth] motor (pinion) sprocket
  z2: [36, 72]            # [teeth] rear-axle sprocket
  chain: null             # or e.g. {pitch: 0.0127, centre_distance: [0.40, 0.44], even_links: true}
                          #   pitch [m] (12.7 mm = 08B / ANSI 40), centre_distance [m] (a number or
                          #   the [min, max] adjustment range), optional links (fixed chain), clearance [m]

parameters:               # bounds of the multi-parameter search (design ranges: EXAMPLES, edit them)
  i12: {lower: 3.0, upper: 5.0, unit: "-"}
  U: {lower: 44.0, upper: 52.0, unit: "V"}
  m0: {lower: 235.0, upper: 260.0, unit: "kg"}
  eta: {lower: 0.94, upper: 0.98, unit: "-"}
  R: {lower: 0.20, upper: 0.25, unit: "m"}
  U_brush: {lower: 1.0, upper: 1.4, unit: "V"}
  R_r: {lower: 8.0, upper: 12.0, unit: "mohm"}
  R_s: {lower: 13.0, upper: 19.0, unit: "mohm"}
  R_wire: {lower: 4.0, upper: 8.0, unit: "mohm"}
  C: {lower: 0.25, upper: 0.40, unit: "-"}
  A: {lower: 0.8, upper: 1.2, unit: "m^2"}

parameter_sets:
  # the kept set of the filtering process for the 40 km/h task (2025 paper, Section 5)
  kept_40kmh: [U, m0, eta, i12, R, U_brush, R_r, R_s]
  drivetrain: [i12, R]

limits:                   # work of one request; over it the request is refused before any simulation,
  sprocket_pairs: 10000   #   naming the fields to narrow. Tooth pairs after the ratio bounds and the chain.
  simulations: 50000      # planned simulated runs of an exact / annealing / multi-parameter search
