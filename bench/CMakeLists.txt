# Benchmarks (bench/README.md). bench_core times the robot model core against Pinocchio on the
# same robot in the same run; bench_core_python.py (run by `tools/workcell bench` after it) does the
# same through workcell._core and pinocchio's Python bindings.

# Pinocchio comes from the `pin` wheel (cmeel): its CMake package, Boost, urdfdom and coal live
# under <site-packages>/cmeel.prefix, which tools/workcell puts on CMAKE_PREFIX_PATH. CMake's
# FindBoost warns about every Boost newer than it knows; the warning is noise here.
#
# bench_core links libpinocchio_default (the algorithms) only, not pinocchio_parsers: the parsers
# pull in urdfdom and the wheel's libtinyxml2.so.11, while workcell_core links the system's
# tinyxml2 (core/CMakeLists.txt); two tinyxml2 ABIs in one executable would interpose each
# other's symbols. pinocchio_reference.cpp builds Pinocchio's model from workcell's instead.
#
# Pinocchio is a reference, so it must never stop the product's configure. QUIET is not enough:
# pinocchioConfig.cmake finds its own dependencies (urdfdom_headers, Boost, coal, ...) with
# find_dependency, and one of those missing is a fatal error inside the config file. So a throwaway
# child project looks for it first; only when that configures is it found here. Otherwise the
# first line of the child's error says why, and bench_core prints it beside its missing column.
set(Boost_NO_WARN_NEW_VERSIONS ON)
set(_probe ${CMAKE_CURRENT_BINARY_DIR}/pinocchio_probe)
file(WRITE ${_probe}/src/CMakeLists.txt
     "cmake_minimum_required(VERSION 3.16)\nproject(pinocchio_probe CXX)\n"
     "set(Boost_NO_WARN_NEW_VERSIONS ON)\nfind_package(pinocchio CONFIG REQUIRED)\n")
execute_process(COMMAND ${CMAKE_COMMAND} -S ${_probe}/src -B ${_probe}/build -G ${CMAKE_GENERATOR}
                        "-DCMAKE_PREFIX_PATH=${CMAKE_PREFIX_PATH}" "-DCMAKE_CXX_COMPILER=${CMAKE_CXX_COMPILER}"
                RESULT_VARIABLE _probe_result OUTPUT_QUIET ERROR_VARIABLE _probe_error)
if(_probe_result EQUAL 0)
  find_package(pinocchio CONFIG QUIET)
  set(_pinocchio_missing "")
else()
  string(REGEX REPLACE "[ \t\n]+" " " _probe_error "${_probe_error}")
  if(_probe_error MATCHES "Could not find a package configuration file provided by \"([^\"]+)\"")
    if(CMAKE_MATCH_1 STREQUAL "pinocchio")
      set(_pinocchio_missing "no pinocchioConfig.cmake on CMAKE_PREFIX_PATH")
    else()
      set(_pinocchio_missing "pinocchioConfig.cmake needs the CMake package of ${CMAKE_MATCH_1}, which is not installed")
    endif()
  else()
    string(REGEX MATCH "CMake Error.*" _pinocchio_missing "${_probe_error}")
    string(SUBSTRING "${_pinocchio_missing}" 0 300 _pinocchio_missing)
    string(REPLACE "\"" "'" _pinocchio_missing "${_pinocchio_missing}")
  endif()
  set(pinocchio_FOUND FALSE)
endif()

add_executable(bench_core bench_core.cpp)
target_link_libraries(bench_core PRIVATE workcell_core)
target_compile_options(bench_core PRIVATE -O3)
set(_bench_rpath "$<TARGET_FILE_DIR:workcell_core>")

if(pinocchio_FOUND)
  message(STATUS "bench_core: comparing against Pinocchio ${pinocchio_VERSION} (${pinocchio_DIR})")
  # Pinocchio's headers stay in their own translation unit, behind a header of plain double
  # arrays: whatever Eigen and Boost they pull in never meets workcell's, and the slow, memory-
  # hungry compile (about a minute and 3 GB) is one file that changes rarely.
  add_library(bench_pinocchio_reference STATIC pinocchio_reference.cpp)
  target_link_libraries(bench_pinocchio_reference PRIVATE pinocchio::pinocchio_default)
  target_compile_options(bench_pinocchio_reference PRIVATE -O3)
  # Pinocchio's algorithms run from libpinocchio_default.so as the wheel ships them (what a Pinocchio
  # user gets). Instantiating them here instead (-UPINOCCHIO_ENABLE_TEMPLATE_INSTANTIATION) was
  # measured: the same times within 3%.
  target_link_libraries(bench_core PRIVATE bench_pinocchio_reference)
  target_compile_definitions(bench_core PRIVATE WORKCELL_BENCH_HAVE_PINOCCHIO)
  list(APPEND _bench_rpath "$<TARGET_FILE_DIR:pinocchio::pinocchio_default>")
else()
  if(NOT _pinocchio_missing)
    set(_pinocchio_missing "pinocchioConfig.cmake configured in the probe but not here")
  endif()
  message(WARNING "bench_core: Pinocchio's CMake package is unusable, so bench_core runs without its reference "
                  "columns: ${_pinocchio_missing}")
  target_compile_definitions(bench_core PRIVATE "WORKCELL_BENCH_PINOCCHIO_MISSING=\"${_pinocchio_missing}\"")
endif()

# Runs from the build tree without LD_LIBRARY_PATH.
set_target_properties(bench_core PROPERTIES BUILD_RPATH "${_bench_rpath}")

# bench_camera: the emulated Kinect's software rasteriser against Bullet ray casts of the same
# scene (sim_bridge/scenes/kinect_obstacles.yaml; workcell_core places the robot's capsules).
# FindBullet's BULLET_INCLUDE_DIRS and BULLET_LIBRARIES are plain variables of the directory that
# calls it (sim_bridge/), so find it here too (its cached paths make that a lookup).
find_package(Bullet REQUIRED)
add_executable(bench_camera bench_camera.cpp)
target_link_libraries(bench_camera PRIVATE sim_camera workcell_core ${BULLET_LIBRARIES})
target_include_directories(bench_camera PRIVATE ${BULLET_INCLUDE_DIRS})
target_compile_definitions(bench_camera PRIVATE WORKCELL_SCENE_DIR="${CMAKE_SOURCE_DIR}/sim_bridge/scenes")

# bench_sim: sim_bridge's real-time factor in lockstep (robot alone, peg-hole contacts, Kinect)
# and its real-time mode beside a bare 1 kHz timer loop.
add_executable(bench_sim bench_sim.cpp)
target_link_libraries(bench_sim PRIVATE sim_emulator)
target_compile_definitions(bench_sim PRIVATE WORKCELL_SCENE_DIR="${CMAKE_SOURCE_DIR}/sim_bridge/scenes"
                                             WORKCELL_SIM_BRIDGE="$<TARGET_FILE:sim_bridge>")
add_dependencies(bench_sim sim_bridge)

# bench_rt: the rt_controller's per-cycle compute in-process (LEAD_THROUGH with the collision
# filter, beside GMR), then the rt_controller and sim_bridge processes over LCM in real-time mode
# beside a bare 1 kHz timer loop and LCM's own round trip.
find_package(Threads REQUIRED)
add_executable(bench_rt bench_rt.cpp)
target_link_libraries(bench_rt PRIVATE rt_control workcell_command_mac lcm Threads::Threads)
target_compile_options(bench_rt PRIVATE -O3)
target_compile_definitions(bench_rt PRIVATE WORKCELL_SCENE_DIR="${CMAKE_SOURCE_DIR}/sim_bridge/scenes"
                                            WORKCELL_RT_CONFIG_DIR="${CMAKE_SOURCE_DIR}/rt_controller/config"
                                            WORKCELL_PYTHON_LOAD="${CMAKE_CURRENT_SOURCE_DIR}/python_load.py"
                                            WORKCELL_SIM_BRIDGE="$<TARGET_FILE:sim_bridge>"
                                            WORKCELL_RT_CONTROLLER="$<TARGET_FILE:rt_controller>")
add_dependencies(bench_rt sim_bridge rt_controller)
