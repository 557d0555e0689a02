cmake_minimum_required(VERSION 3.8)
project(etoc_msgs)

find_package(ament_cmake REQUIRED)
find_package(rosidl_default_generators REQUIRED)
find_package(builtin_interfaces REQUIRED)

# msg/ links to etoc_msgs_schema/msg: the .msg files have one home.
file(GLOB etoc_msg_files CONFIGURE_DEPENDS RELATIVE "${CMAKE_CURRENT_SOURCE_DIR}" "${CMAKE_CURRENT_SOURCE_DIR}/msg/*.msg")
list(SORT etoc_msg_files)

rosidl_generate_interfaces(${PROJECT_NAME}
  ${etoc_msg_files}
  DEPENDENCIES builtin_interfaces
)

ament_export_dependencies(rosidl_default_runtime)
ament_package()
