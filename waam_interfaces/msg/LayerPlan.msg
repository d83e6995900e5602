# The plan of the layer about to be printed, published by the build sequencer at each layer
# start (latched, transient-local). The controller derives its targets from it. SI units.
std_msgs/Header header
string build_id               # identifier of the build
string strategy               # baseline, loglog, rnn, rnn_adaptive or program
uint32 layer                  # layer index i
uint32 n_layers               # layers planned for the part
int8 direction                # +1: s runs 0 -> L, -1: s runs L -> 0
float64 path_length           # m, L
float64 target_width          # m, w*
float64[] s                   # m, grid of absolute path positions for the two arrays below
float64[] target_height       # m, h^(i)*(s): target total height after this layer (the
                              # plan less the sequencer's layer reference offset)
float64[] previous_height     # m, h^(i-1)(s): measured height after the previous layer
float64[] program_fraction    # 1, open-loop input program (strategy 'program'): position
                              # along the path in the travel direction, 0 start .. 1 end
float64[] program_torch_speed # m/s, v_T at each program_fraction
float64[] program_wire_feed_rate  # m/s, v_W at each program_fraction
float64 start_factor          # 1, start program: v_T times 1 + (start_factor - 1)(1 - d /
                              # start_length) over the first start_length of travel (d:
                              # from the arc-on point), in [0.25, 4]
float64 start_length          # m, in [0, 0.05]; 0: no start program
float64 crater_fill_time      # s, crater fill at arc off, in [0, 10]: the robot program
                              # holds the torch at the path end this long with the arc on,
                              # then runs out and turns the arc off; 0: none
float64 crater_fill_feed_ratio  # 1, in [0, 1]: the fill's v_W over the layer's last
                              # commanded v_W (the controller holds it at v_W,min or above)
float64 start_time            # s, clock time at which the layer is to start (arc on); a
                              # simulator does not run its clock past it before arc on
float64 interpass_temperature # degC, interpass wait (0: none): from start_time on, the
                              # layer starts at the first whole second of the wait at which
                              # the interpass_temperature reading at its start point is at or
                              # below this, at the latest at start_deadline; a simulator
                              # steps its clock by 1 s from start_time, publishing the
                              # reading, and stands at the first reading at or below it
float64 start_deadline        # s, clock time of the latest start under the interpass wait
bool active                   # false: build finished or aborted, controller goes idle
