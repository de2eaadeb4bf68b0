cmake_minimum_required(VERSION 3.8)
project(pantograph_msgs)

find_package(ament_cmake REQUIRED)
find_package(rosidl_default_generators REQUIRED)
find_package(std_msgs REQUIRED)
find_package(geometry_msgs REQUIRED)
find_package(nav_msgs REQUIRED)

rosidl_generate_interfaces(${PROJECT_NAME}
  "msg/VoltageCommand.msg"
  "msg/StateEstimate.msg"
  "msg/JointReference.msg"
  "msg/ControllerState.msg"
  "msg/DesignParameter.msg"
  "msg/PathSpec.msg"
  "srv/ComputeIK.srv"
  "srv/StartTrajectory.srv"
  "srv/ConfigureController.srv"
  "srv/ResetSimulation.srv"
  "srv/SetDisturbance.srv"
  "action/FollowPath.action"
  "action/ExecuteJob.action"
  DEPENDENCIES std_msgs geometry_msgs nav_msgs
)

ament_export_dependencies(rosidl_default_runtime)
ament_package()
