# Torch state streamed by the robot driver (torch_state_rate, 50 Hz in the simulated cell;
# joint_states go out at the feedback rate, 250 Hz). SI units (REP 103).
std_msgs/Header header        # stamp: time of the robot feedback sample
uint32 layer                  # layer index i the robot is executing
int8 direction                # +1: s runs 0 -> L, -1: s runs L -> 0
float64 s                     # m, torch position along the wall, measured from its s = 0 end
float64 speed                 # m/s, measured torch speed along the path (>= 0)
float64 commanded_speed       # m/s, torch speed setpoint the robot is tracking (after its limits)
float64 path_length           # m, length L of the layer path
bool moving                   # true while the torch moves along the layer path
bool at_path_end              # true once the torch reached the end of the layer path
bool crater_fill              # true while the torch stands at the path end for the layer
                              # plan's crater fill (the arc still on)
