# Process command for one control period (10 Hz): what the robot and the wire feeder apply
# from header.stamp until the next command. SI units (REP 103).
uint8 MODE_NOMINAL=0          # the selected strategy produced this command
uint8 MODE_FALLBACK_HOLD=1    # a fault was detected: last safe command held
uint8 MODE_FALLBACK_LOGLOG=2  # a fault was detected: static log-log inversion used
uint8 MODE_IDLE=3             # no layer in progress (arc off, torch parked)
uint8 MODE_CRATER_FILL=4      # the crater fill at the path end: torch_speed 0 (the torch
                              # stands), wire_feed_rate the fill's v_W

std_msgs/Header header        # stamp: start t_k of the control period k the command is for
float64 torch_speed           # m/s, torch travel speed v_T along the path (>= 0)
float64 wire_feed_rate        # m/s, wire feed rate v_W (>= 0)
bool arc_on                   # true while the layer is being deposited
uint32 layer                  # layer index i, 0 for the first layer
int8 direction                # +1: s runs 0 -> L, -1: s runs L -> 0
uint32 period                 # control period index k within the layer (0 at arc on)
uint8 mode                    # one of MODE_*
