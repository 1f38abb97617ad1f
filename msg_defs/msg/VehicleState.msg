# Full simulated state of the car at one integration step (every output of model.md).
# All quantities in SI units; the unit of each field is given in its comment.
# "f" = front (driven) wheel / axle, "b" = back wheel / axle.

std_msgs/Header header      # stamp = simulation time of this sample; frame_id = car name

float64 t                   # [s] time since the start of the run
float64 s                   # [m] distance travelled
float64 v                   # [m/s] car speed
float64 a                   # [m/s^2] car acceleration

float64 omega_f             # [rad/s] front wheel angular speed
float64 omega_b             # [rad/s] back wheel angular speed
float64 alpha_f             # [rad/s^2] front wheel angular acceleration
float64 alpha_b             # [rad/s^2] back wheel angular acceleration

float64 f_tf                # [N] front tyre tangential (traction) force
float64 f_tb                # [N] back tyre tangential force
float64 f_nf                # [N] front tyre normal force
float64 f_nb                # [N] back tyre normal force

float64 t_f                 # [N] front shaft horizontal load
float64 t_b                 # [N] back shaft horizontal load
float64 n_f                 # [N] front shaft vertical load
float64 n_b                 # [N] back shaft vertical load

float64 m_roll_f            # [N*m] front rolling-resistance moment
float64 m_roll_b            # [N*m] back rolling-resistance moment
float64 m_bear_f            # [N*m] front bearing friction moment
float64 m_bear_b            # [N*m] back bearing friction moment

float64 slip_f              # [m/s] front slip speed, omega_f*R - v
float64 slip_b              # [m/s] back slip speed, omega_b*R - v
bool sliding_f              # [1] true while the front tyre slides (kinetic friction regime)
bool sliding_b              # [1] true while the back tyre slides

float64 f_air               # [N] aerodynamic drag force
float64 current             # [A] motor current
float64 m_motor             # [N*m] motor shaft torque
float64 omega_motor         # [rad/s] motor shaft angular speed
float64 e_cons              # [J] electrical energy consumed since the start of the run
float64 u_term              # [V] supply (terminal) voltage used at this step
