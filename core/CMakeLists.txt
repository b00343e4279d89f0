# workcell_core: the robot model shared by rt_controller, sim_bridge and Python (workcell._core).
find_package(tinyxml2 REQUIRED)

add_library(workcell_core SHARED
  src/model.cpp
  src/urdf.cpp
  src/kinematics.cpp
  src/dynamics.cpp
  src/inverse_kinematics.cpp
  src/collision.cpp
)
target_include_directories(workcell_core PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/include)
target_link_libraries(workcell_core PUBLIC Eigen3::Eigen PRIVATE tinyxml2::tinyxml2 yaml-cpp)
target_compile_definitions(workcell_core PRIVATE WORKCELL_DEFAULT_MODEL_DIR="${WORKCELL_MODEL_DIR}")
target_compile_options(workcell_core PRIVATE -O3)

add_subdirectory(test)
