# rt_controller: the 1 kHz controller, clocked by DSA_STATUS. Each layer is its own library with its
# own tests; the process (src/main.cpp) chains them.
add_library(rt_collision_filter STATIC src/collision_filter.cpp)
target_include_directories(rt_collision_filter PUBLIC src)
target_link_libraries(rt_collision_filter PUBLIC workcell_core)
target_compile_options(rt_collision_filter PRIVATE -O3)

add_library(rt_force STATIC src/payload_identification.cpp src/compliance.cpp)
target_include_directories(rt_force PUBLIC src)
target_link_libraries(rt_force PUBLIC workcell_core workcell_kernels workcell_lcmtypes_cpp PRIVATE yaml-cpp)  # kernels: GMR
target_compile_options(rt_force PRIVATE -O3)

add_library(rt_reference STATIC src/joint_trajectory.cpp src/cartesian_path.cpp src/velocity_otg.cpp src/joint_position_otg.cpp
            src/safety.cpp)
target_include_directories(rt_reference PUBLIC src)
target_link_libraries(rt_reference PUBLIC workcell_core workcell_lcmtypes_cpp)
target_compile_options(rt_reference PRIVATE -O3)

function(rt_controller_test name)
  add_executable(${name} test/${name}.cpp)
  target_link_libraries(${name} PRIVATE ${ARGN} GTest::gtest_main)
  target_include_directories(${name} PRIVATE ${CMAKE_SOURCE_DIR}/core/test)  # allocation_counter.hpp, error_of.hpp
  add_test(NAME rt_controller.${name} COMMAND ${name})
endfunction()

rt_controller_test(collision_filter_test rt_collision_filter)
rt_controller_test(force_test rt_force)
rt_controller_test(reference_test rt_reference)

add_library(rt_control STATIC src/servo.cpp src/mode.cpp src/trajectory_mode.cpp src/twist_mode.cpp src/hybrid_force_mode.cpp
            src/stream_mode.cpp src/lq_tracking_mode.cpp src/other_arm.cpp src/controller.cpp)
target_include_directories(rt_control PUBLIC src)
target_link_libraries(rt_control PUBLIC rt_collision_filter rt_force rt_reference workcell_lcmtypes_cpp PRIVATE yaml-cpp)
target_compile_options(rt_control PRIVATE -O3)
rt_controller_test(controller_test rt_control)
rt_controller_test(other_arm_test rt_control)
rt_controller_test(stream_test rt_control)
rt_controller_test(servo_test rt_control)
rt_controller_test(realtime_buffer_test rt_control)
if(EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/test/lq_test.cpp)  # helper "lq" is writing it
  rt_controller_test(lq_test rt_control)
  target_link_libraries(lq_test PRIVATE yaml-cpp)  # the config section it reads the params from
endif()
rt_controller_test(command_mac_test workcell_command_mac workcell_lcmtypes_cpp)
target_compile_definitions(controller_test PRIVATE WORKCELL_RT_CONFIG_DIR="${CMAKE_CURRENT_SOURCE_DIR}/config")
target_compile_definitions(stream_test PRIVATE WORKCELL_RT_CONFIG_DIR="${CMAKE_CURRENT_SOURCE_DIR}/config")

add_executable(rt_controller src/main.cpp)
target_link_libraries(rt_controller PRIVATE rt_control workcell_command_mac lcm)
target_compile_definitions(rt_controller PRIVATE WORKCELL_RT_CONFIG_DIR="${CMAKE_CURRENT_SOURCE_DIR}/config")

add_executable(ft_calibrate src/ft_calibrate.cpp)
target_link_libraries(ft_calibrate PRIVATE rt_force workcell_command_mac workcell_lcmtypes_cpp lcm)
