cmake_minimum_required(VERSION 3.8)
project(waam_interfaces)

find_package(ament_cmake REQUIRED)
find_package(rosidl_default_generators REQUIRED)
find_package(std_msgs REQUIRED)
find_package(ament_cmake_python REQUIRED)

rosidl_generate_interfaces(${PROJECT_NAME}
  "msg/ArcState.msg"
  "msg/BeadGeometry.msg"
  "msg/ControlStep.msg"
  "msg/LayerPlan.msg"
  "msg/LayerRecord.msg"
  "msg/LayerStats.msg"
  "msg/LineProfile.msg"
  "msg/ModelInfo.msg"
  "msg/ModelPrediction.msg"
  "msg/ProcessCommand.msg"
  "msg/TorchState.msg"
  "msg/WireFeedState.msg"
  "srv/FineTune.srv"
  "action/BuildPart.action"
  DEPENDENCIES std_msgs
)

# Shared node helpers (parameters with ranges, QoS profiles, time), no numeric code.
ament_python_install_package(waam_common)

ament_export_dependencies(rosidl_default_runtime)
ament_package()
