# Result of the filtering (sensitivity screening) process of model.md for one output:
# ranking of the inputs, Table A1/A2 figures, the kept set and the resulting speed band.
# Arrays indexed like `inputs` have one entry per input.

std_msgs/Header header              # stamp = time the report was computed
string output_name                  # [-] name of the analysed output, e.g. "speed_at_t_star"
string output_unit                  # [-] SI unit of the output, e.g. "m/s" or "s"
float64 y0                          # [output_unit] output at the nominal parameters
float64 delta                       # [1] relative perturbation used for the finite differences
float64 budget_total                # [1] allowed total relative uncertainty of the output
float64 budget_per_input            # [1] allowed relative uncertainty share per input

string[] inputs                     # [-] input (parameter) names, ranked (most influential first)
float64[] a1_pct                    # [%] Table A1 figure per input (relative output change for +delta)
float64[] a2_pct                    # [%] Table A2 figure per input (output uncertainty share)
float64[] derivative                # [output_unit / input unit] partial derivative dy/dx per input
float64[] uncertainty               # [input unit] absolute standard uncertainty of each input
float64[] contribution              # [output_unit] |dy/dx| * uncertainty per input
bool[] within_allowed               # [-] true if the input's contribution is within budget_per_input
string[] kept                       # [-] inputs kept (not filtered out) after screening

float64 delta_y                     # [output_unit] combined uncertainty of the output from the kept set
float64[] band_t                    # [s] time axis of the speed uncertainty band
float64[] band_v                    # [m/s] nominal speed at band_t
float64[] band_dv                   # [m/s] speed uncertainty (half width) at band_t

string voltage_source               # [-] "table1" (published U) or "measured" (filter estimate)
float64 voltage                     # [V] supply voltage used
float64 voltage_uncertainty         # [V] standard uncertainty of that voltage
float64 spearman_vs_published       # [1] Spearman rank correlation of this ranking vs the published one
string[] flagged_nonlinear          # [-] inputs whose response was flagged as non-linear
