# One service per node process of the graph (cell_sim holds the simulated hardware nodes:
# robot_streaming, wire_feed_driver, power_source, line_scanner). On a real cell, drop
# cell_sim and run the drivers instead. Host networking keeps DDS discovery simple.
x-waam: &waam
  image: waam:jazzy
  build:
    context: ..
    dockerfile: docker/Dockerfile
  network_mode: host
  ipc: host
  environment:
    - ROS_DOMAIN_ID=${ROS_DOMAIN_ID:-42}
    - ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST

services:
  cell_sim:
    <<: *waam
    command: >
      ros2 run waam_sim_hw cell_sim --ros-args
      --params-file /ws/install/waam_sim_hw/share/waam_sim_hw/config/cell_sim.yaml
      --params-file /ws/install/waam_sim_hw/share/waam_sim_hw/config/robot_streaming.yaml
      --params-file /ws/install/waam_sim_hw/share/waam_sim_hw/config/wire_feed_driver.yaml
      --params-file /ws/install/waam_sim_hw/share/waam_sim_hw/config/power_source.yaml
      --params-file /ws/install/waam_scanner/share/waam_scanner/config/line_scanner.yaml
  profile_processor:
    <<: *waam
    command: >
      ros2 run waam_scanner profile_processor --ros-args
      --params-file /ws/install/waam_scanner/share/waam_scanner/config/profile_processor.yaml
  rnn_prediction:
    <<: *waam
    command: >
      ros2 run waam_model rnn_prediction --ros-args
      --params-file /ws/install/waam_model/share/waam_model/config/rnn_prediction.yaml
  model_adapter:
    <<: *waam
    command: >
      ros2 run waam_model model_adapter --ros-args
      --params-file /ws/install/waam_model/share/waam_model/config/model_adapter.yaml
  geometry_controller:
    <<: *waam
    command: >
      ros2 run waam_controller geometry_controller --ros-args
      --params-file /ws/install/waam_controller/share/waam_controller/config/geometry_controller.yaml
  build_sequencer:
    <<: *waam
    command: >
      ros2 run waam_controller build_sequencer --ros-args
      --params-file /ws/install/waam_controller/share/waam_controller/config/build_sequencer.yaml
