# Filtered estimate of the supply voltage U(t) from measured samples; replaces the
# Table 1 value of U in the simulation when available.

std_msgs/Header header              # stamp = time the estimate refers to (end of the window)
float64 voltage                     # [V] estimated supply voltage
float64 uncertainty                 # [V] standard uncertainty of voltage (1 sigma)
uint64 samples_accepted             # [1] samples used since start
uint64 samples_rejected_nan         # [1] samples rejected because NaN/Inf
uint64 samples_rejected_range       # [1] samples rejected because outside the allowed range
uint64 samples_rejected_order       # [1] samples rejected because older than already processed ones
uint64 samples_rejected_duplicate   # [1] samples rejected because already received (repeated batch)
float64 window                      # [s] length of the averaging/filter window
string source                       # [-] where the samples came from, e.g. topic name or MCAP file
