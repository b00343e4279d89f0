cmake_minimum_required(VERSION 3.22)
project(workcell LANGUAGES C CXX)

set(CMAKE_CXX_STANDARD 17)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_POSITION_INDEPENDENT_CODE ON)
if(NOT CMAKE_BUILD_TYPE)
  set(CMAKE_BUILD_TYPE Release)
endif()
add_compile_options(-Wall -Wextra)

# Everything Python imports from the build (the _core module, generated LCM types) lands here;
# python/workcell/__init__.py adds this folder to the package path.
set(WORKCELL_PYTHON_OUT ${CMAKE_BINARY_DIR}/python/workcell)
file(MAKE_DIRECTORY ${WORKCELL_PYTHON_OUT})

find_package(Eigen3 3.4 REQUIRED NO_MODULE)
find_package(yaml-cpp REQUIRED)
find_package(lcm REQUIRED)           # from the lcm wheel in .venv (tools/workcell passes its prefix)
find_package(Python COMPONENTS Interpreter Development.Module REQUIRED)
find_package(pybind11 CONFIG REQUIRED)
find_package(GTest REQUIRED)

enable_testing()

# Where the robot description lives, so tests and tools find it without a working directory.
set(WORKCELL_MODEL_DIR ${CMAKE_SOURCE_DIR}/model)

# The libFuzzer build (fuzz/README.md): its own build directory, clang with ASan and UBSan, and only
# the folders its targets link; `tools/workcell fuzz` configures it. The main build never has it.
option(WORKCELL_FUZZ "configure the libFuzzer targets of fuzz/ instead of the project" OFF)
if(WORKCELL_FUZZ)
  include(fuzz/fuzz.cmake)
  return()
endif()

add_subdirectory(lcmtypes)
add_subdirectory(core)
add_subdirectory(kernels)
add_subdirectory(planning_ompl)
add_subdirectory(python)
add_subdirectory(sim_bridge)
add_subdirectory(rt_controller)
add_subdirectory(logger)
add_subdirectory(perception_pcl)
add_subdirectory(bench)
