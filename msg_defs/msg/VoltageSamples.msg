# A batch of equally spaced battery-voltage samples from one logger channel
# (e.g. an NI 9239 behind a voltage divider, bridged into ROS). High sample rates
# (up to 50 kS/s per channel) are sent as batches instead of one message per sample.

std_msgs/Header header      # stamp = acquisition time of samples[0]; frame_id = logger/device name
uint64 sequence             # [1] batch counter per channel, +1 per message (gaps = lost batches)
string channel              # [-] logger channel name, e.g. "ai0"
float64 sample_period       # [s] time between consecutive samples (1 / sample rate)
string unit                 # [-] unit of samples: "V" or "mV"
float32[] samples           # [V or mV, see unit] the samples, oldest first; NaN marks a bad sample
