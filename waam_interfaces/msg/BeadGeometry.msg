# Bead geometry extracted from the line profiles of one control period. SI units (REP 103).
std_msgs/Header header        # stamp: end of the control period the profiles were taken in
uint32 layer                  # layer index i
int8 direction                # torch direction, +1 or -1
float64 s                     # m, path position the measurement belongs to (scanner position)
float64 layer_height          # m, layer height increment dh against the previous layer's top
float64 width                 # m, bead width w between the detected edges
float64 total_height          # m, wall top height above the substrate
bool valid                    # false: the profiles could not be read; numbers are NaN
uint32 n_profiles             # line profiles used (valid ones)
string reason                 # empty when valid, else why the measurement is invalid
