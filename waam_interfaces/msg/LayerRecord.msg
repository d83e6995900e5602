# Everything recorded for one layer, sampled once per control period, aligned by the torch
# path position s (Section II.B). Arrays have equal length. SI units (REP 103).
std_msgs/Header header        # stamp: time the layer was closed
string build_id               # the build the layer belongs to
string strategy               # baseline, loglog, rnn or rnn_adaptive
uint32 model_version          # model version active during the layer
float64[] s                   # m, torch path position at the end of each control period
float64[] torch_speed         # m/s, v_T applied in each period
float64[] wire_feed_rate      # m/s, v_W applied in each period
float64[] layer_height        # m, measured dh at s (NaN where no valid measurement)
float64[] width               # m, measured w at s (NaN where no valid measurement)
float64[] total_height        # m, measured wall top at s after this layer (NaN if none)
float64[] predicted_layer_height  # m, model prediction of dh (NaN when not predicted)
float64[] predicted_width     # m, model prediction of w (NaN when not predicted)
float64[] target_layer_height # m, target dh*
float64[] target_width        # m, target w*
float64[] temperature         # degC, temperature proxy behind the torch (NaN if none)
LayerStats stats
