# Work limits of the sensitivity methods (racecar_sim_ros.analysis.sensitivity; `racecar_sim screen`,
# the Python API). Each method allocates in proportion to a number its caller gives; a request over
# a limit is refused at once, before any run, naming the option, the value and the limit. Raise a
# limit here for a batch job on a big machine. The optimiser's limits are in optimization.yaml.

limits:
  monte_carlo_samples: 100000   # Monte Carlo draws (--monte-carlo N; monte_carlo(n_samples=...))
  sobol_runs: 100000            # runs of a Sobol design, N (k + 2) (--sobol-max-runs, --sobol-n; sobol_indices)
  morris_trajectories: 2000     # Morris trajectories r, r (k + 1) runs (--morris R; morris_screen)
  band_points: 2000             # points of the speed band over (0, t*] (CarModel n_band)
  output_values: 25000000       # values one evaluation holds: runs x (1 + band points) (a Monte Carlo with its band)
  study_starts: 1000            # start points of a model-structure fit (model-study --starts; FitSettings.starts)
  study_evaluations: 20000      # evaluations per structure (model-study --max-evals; FitSettings.max_evals)
