# The libFuzzer targets (fuzz/README.md), configured through fuzz/fuzz.cmake in a build of their own.
#
# fuzz_targets builds them all, and writes targets.tsv beside them: one line per target,
# `name<TAB>executable<TAB>seeds`, where seeds says which corpus fuzz/make_seeds.py writes for it
# (a message type, or a kind of file). `tools/workcell fuzz` reads that list; nothing else names the
# targets.

set(_lines "")
set(_targets "")
function(workcell_fuzz_target name source seeds)
  add_executable(fuzz_${name} targets/${source})
  target_link_options(fuzz_${name} PRIVATE -fsanitize=fuzzer)
  target_link_libraries(fuzz_${name} PRIVATE ${ARGN})
  set(_targets ${_targets} fuzz_${name} PARENT_SCOPE)
  set(_lines "${_lines}${name}\t$<TARGET_FILE:fuzz_${name}>\t${seeds}\n" PARENT_SCOPE)
endfunction()

# One decoder target per message type, from the folder itself: a new lcmtypes/*.lcm gets its
# target at the next configure (the glob is re-checked at every build).
file(GLOB _lcm_files CONFIGURE_DEPENDS ${CMAKE_SOURCE_DIR}/lcmtypes/*.lcm)
list(SORT _lcm_files)
foreach(_file IN LISTS _lcm_files)
  get_filename_component(_type ${_file} NAME_WE)
  workcell_fuzz_target(decode_${_type} decode.cpp message:${_type} workcell_lcmtypes_cpp)
  target_compile_definitions(fuzz_decode_${_type} PRIVATE WORKCELL_FUZZ_TYPE=${_type}
                             WORKCELL_FUZZ_HEADER="workcell/${_type}.hpp")
endforeach()

# The validating entry points: what a process does with a packet after decoding it.
set(_rt_config ${CMAKE_SOURCE_DIR}/rt_controller/config/controller.yaml)
foreach(_entry controller_command:1:message:controller_command_t
               skill_model:2:message:skill_model_t
               obstacle_list:3:message:obstacle_list_t
               teleop_target:4:message:teleop_target_t)
  string(REPLACE ":" ";" _entry ${_entry})
  list(GET _entry 0 _name)
  list(GET _entry 1 _number)
  list(GET _entry 3 _type)
  workcell_fuzz_target(${_name} controller.cpp message:${_type} rt_control)
  target_compile_definitions(fuzz_${_name} PRIVATE WORKCELL_FUZZ_ENTRY=${_number} WORKCELL_RT_CONFIG_FILE="${_rt_config}")
endforeach()
# The amplifier's source alone, not its library sim_devices: that one also holds the Bullet world,
# whose compile under the sanitizers would be most of this build's time.
workcell_fuzz_target(dsa_command dsa_command.cpp message:dsa_command_t workcell_core workcell_lcmtypes_cpp)
target_sources(fuzz_dsa_command PRIVATE ${CMAKE_SOURCE_DIR}/sim_bridge/src/dsa.cpp)
target_include_directories(fuzz_dsa_command PRIVATE ${CMAKE_SOURCE_DIR}/sim_bridge/src)
workcell_fuzz_target(point_cloud point_cloud.cpp message:point_cloud_t perception_segmentation workcell_lcmtypes_cpp)
workcell_fuzz_target(frame_list frame_list.cpp message:frame_list_t perception_calibration)

# The C++ readers of files, the input being the file.
foreach(_entry controller_config:1:file:controller_config:rt_control
               scene:2:file:scene:sim_scene
               payload:3:file:payload:rt_force
               urdf:4:file:urdf:workcell_core
               drivetrain:5:file:drivetrain:workcell_core
               collision:6:file:collision:workcell_core)
  string(REPLACE ":" ";" _entry ${_entry})
  list(GET _entry 0 _name)
  list(GET _entry 1 _number)
  list(GET _entry 3 _kind)
  list(GET _entry 4 _library)
  workcell_fuzz_target(${_name}_file file_reader.cpp file:${_kind} ${_library})
  target_compile_definitions(fuzz_${_name}_file PRIVATE WORKCELL_FUZZ_ENTRY=${_number})
endforeach()
# scene.hpp is in sim_scene's include folder, config.hpp in the core's.
target_link_libraries(fuzz_scene_file PRIVATE workcell_core)

file(GENERATE OUTPUT ${CMAKE_CURRENT_BINARY_DIR}/targets.tsv CONTENT "${_lines}")
# The Python message types too: fuzz/make_seeds.py encodes the seed messages with them.
add_custom_target(fuzz_targets DEPENDS ${_targets} workcell_lcmtypes_python)
