# Progress of a running gear-ratio search (published while a request is served).

std_msgs/Header header      # stamp = wall/sim time of this progress report
uint64 request_id           # [1] id of the request this progress belongs to
uint32 evaluations          # [1] objective evaluations so far
float64 current_x           # [1] gear ratio currently evaluated
float64 current_f           # [objective unit: s, m/s or J] objective at current_x
float64 best_x              # [1] best gear ratio found so far
float64 best_f              # [objective unit: s, m/s or J] objective at best_x
float64 fraction            # [1] estimated fraction of the search done, 0..1
string method               # [-] "exact", "annealing" or "sprocket"
