# What the controller decided in control period k, published with every command (10 Hz).
# Lets recorders and the report see targets and predictions next to the inputs. SI units.
std_msgs/Header header        # stamp: t_k, equal to the stamp of the command
uint32 layer                  # layer index i
uint32 period                 # control period index k within the layer
string strategy               # baseline, loglog, rnn or rnn_adaptive
float64 s                     # m, torch path position at t_k
float64 s_target              # m, path position the torch reaches at the end of period k
float64[2] input_previous     # m/s, u_{k-1} = [v_T, v_W] as applied
float64[2] input              # m/s, u_k = [v_T, v_W] commanded
float64[2] target             # m, y*_{k+1} = [dh*, w*] at s_target
float64[2] predicted          # m, predicted [dh, w] for u_k (NaN without a model)
string qp_status              # OSQP status of the tick ('' when no QP was solved)
string fallback_reason        # '' when nominal, else why the controller fell back
uint32 model_version          # model version of the prediction used (0: none)
