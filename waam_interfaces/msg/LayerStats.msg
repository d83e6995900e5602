# Statistics of one finished layer. SI units (REP 103).
uint32 layer                  # layer index i
int8 direction                # +1 or -1
float64 height_sd             # m, SD of the total wall height h(s) along the layer's path
                              # (each sample weighs the length of path it stands for)
float64 width_sd              # m, SD of the bead width w(s) along the path, likewise
float64 height_sd_ex          # m, as height_sd with the edge zones excluded
float64 width_sd_ex           # m, as width_sd with the edge zones excluded
float64 edge_exclusion        # m, length excluded at each arc on/off end for the *_ex values
float64 mean_layer_height     # m, mean dh over the layer
float64 mean_width            # m, mean w along the path
float64 dh_prediction_mae     # m, mean |dh - dh predicted| (NaN when no prediction)
float64 w_prediction_mae      # m, mean |w - w predicted| (NaN when no prediction)
float64 temperature_sd        # degC, SD of the temperature proxy over the layer (NaN if none)
uint32 fallback_count         # control periods in which the controller fell back
float64 dwell                 # s, clock time from the end of the previous layer to this
                              # layer's arc on (NaN for the first layer of a build)
float64 start_temperature     # degC, interpass reading at the start point when the layer
                              # started under the interpass wait (NaN otherwise)
