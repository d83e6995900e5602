# Wire feed report at a control-period boundary t_k (10 Hz), published by the wire-feed
# driver. It closes period k-1 (the feed actually applied in it) and opens period k; the
# prediction node steps its model on it. SI units (REP 103).
std_msgs/Header header        # stamp: t_k, the boundary between period k-1 and period k
uint32 layer                  # layer index i
uint32 period                 # k, the control period that starts now (0 at arc on)
float64 commanded             # m/s, wire feed rate commanded for period k-1
float64 applied               # m/s, wire feed rate applied in period k-1 (bounds, quantisation)
bool clipped                  # true when the period k-1 command was outside the bounds
bool arc_on                   # true when the arc burns (wire feeds) in period k
