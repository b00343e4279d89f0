# workcell_planning_ompl: the chapter-7 planner's OMPL baseline (RRTConnect and PathSimplifier on
# the core's capsule distances), CFS's fallback reference. Python reaches it through
# workcell._ompl. Debian's libompl-dev installs its CMake config as omplConfig.cmake (package name
# "ompl"), which sets variables only, no imported target.
find_package(ompl REQUIRED)
add_library(workcell_planning_ompl STATIC src/rrt_connect.cpp)
target_include_directories(workcell_planning_ompl PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/include)
target_include_directories(workcell_planning_ompl SYSTEM PRIVATE ${OMPL_INCLUDE_DIRS})
target_link_libraries(workcell_planning_ompl PUBLIC workcell_core PRIVATE ${OMPL_LIBRARIES})
target_compile_options(workcell_planning_ompl PRIVATE -O3)

add_executable(rrt_connect_test test/rrt_connect_test.cpp)
target_link_libraries(rrt_connect_test PRIVATE workcell_planning_ompl GTest::gtest_main)
target_include_directories(rrt_connect_test PRIVATE ${CMAKE_SOURCE_DIR}/core/test)  # error_of.hpp
add_test(NAME planning_ompl.rrt_connect_test COMMAND rrt_connect_test)
