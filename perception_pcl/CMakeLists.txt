# perception_pcl: the objects on the table in a camera's point cloud, on OBJECT_CLOUDS
# (docs/perception_pcl.md). PCL stays private to this process, and to one translation unit of it
# (src/segmentation.cpp): its headers compile slowly.
#
# PCL's own PCLConfig.cmake is not used: it looks for Boost, and on CMAKE_PREFIX_PATH the cmeel
# prefix (Pinocchio's wheel, bench/) offers a Boost 1.90 that PCL was not built with; finding the
# system Boost here instead would cache Boost_DIR for bench/'s Pinocchio. The headers and the
# libraries are found directly; PCL's headers then take the system Boost from /usr/include.
find_path(PCL_INCLUDE_DIR pcl/point_types.h PATH_SUFFIXES pcl-1.14 pcl-1.13 pcl-1.12 pcl-1.11 pcl-1.10)
find_path(FLANN_INCLUDE_DIR flann/flann.hpp)
set(_pcl_libraries "")
foreach(_component segmentation features filters search kdtree common)
  find_library(PCL_${_component}_LIBRARY pcl_${_component})
  if(NOT PCL_${_component}_LIBRARY)
    message(FATAL_ERROR "perception_pcl: libpcl_${_component} not found (Debian: apt-get install libpcl-dev)")
  endif()
  list(APPEND _pcl_libraries ${PCL_${_component}_LIBRARY})
endforeach()
if(NOT PCL_INCLUDE_DIR OR NOT FLANN_INCLUDE_DIR)
  message(FATAL_ERROR "perception_pcl: the PCL or FLANN headers were not found (Debian: apt-get install libpcl-dev)")
endif()

# Transport-free: cloud -> objects.
add_library(perception_segmentation STATIC src/segmentation.cpp)
target_include_directories(perception_segmentation PUBLIC src)
target_include_directories(perception_segmentation SYSTEM PRIVATE ${PCL_INCLUDE_DIR} ${FLANN_INCLUDE_DIR})
target_link_libraries(perception_segmentation PUBLIC Eigen3::Eigen PRIVATE ${_pcl_libraries})
target_compile_options(perception_segmentation PRIVATE -O3)

# The camera's pose from the cell's FRAMES (no scene or calibration file of its own: the process
# includes no other process's sources).
add_library(perception_calibration STATIC src/calibration.cpp)
target_include_directories(perception_calibration PUBLIC src)
target_link_libraries(perception_calibration PUBLIC Eigen3::Eigen workcell_lcmtypes_cpp)

add_executable(perception_pcl src/main.cpp)
target_link_libraries(perception_pcl PRIVATE perception_segmentation perception_calibration workcell_core workcell_lcmtypes_cpp lcm)

add_executable(segmentation_test test/segmentation_test.cpp)
target_link_libraries(segmentation_test PRIVATE perception_segmentation perception_calibration GTest::gtest_main)
add_test(NAME perception_pcl.segmentation_test COMMAND segmentation_test)
