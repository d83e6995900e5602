"""In-process runners (no ROS): closed-loop builds and campaigns on the plant of
waam_sim_hw with the controller core of waam_controller and the models of waam_model."""
