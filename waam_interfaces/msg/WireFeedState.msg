# Wire feed actually applied during the control period that just ended, published by the
# wire-feed driver at the control rate (10 Hz). SI units (REP 103).
std_msgs/Header header        # stamp: end t_{k+1} of the period the feed was applied in
uint32 layer                  # layer index i
uint32 period                 # control period index k the applied feed belongs to
float64 commanded             # m/s, wire feed rate that was commanded for period k
float64 applied               # m/s, wire feed rate applied after bounds and quantisation
bool clipped                  # true when the command was outside the hardware bounds
