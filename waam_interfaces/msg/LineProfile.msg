# One raw laser line of the line scanner across the bead (250 Hz). Points are in the scanner
# line frame: y lateral across the wall, z height above the substrate plate. SI units.
std_msgs/Header header        # stamp: exposure time; frame_id: the scanner frame
uint32 layer                  # layer index i being printed when the line was taken
int8 direction                # torch direction, +1 or -1
float64 s                     # m, path position of the laser line (trails the torch)
float64 torch_s               # m, torch path position at the exposure time
float32[] y                   # m, lateral coordinate of each point, ascending
float32[] z                   # m, height of each point above the substrate; NaN = no return
