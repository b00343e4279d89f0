# sim_bridge: the Bullet emulator of the cell's hardware (DSA, F/T sensor, gripper, Kinect),
# speaking the same LCM channels as a hardware driver would (docs/channels.md, docs/scenes.md).
find_package(Bullet REQUIRED)
find_package(OpenCV REQUIRED COMPONENTS core imgcodecs)

# Scene files: plain data, no physics, and the exact geometry of their cylinders against hole
# blocks and boxes (cylinder_contact.hpp); read through workcell_core's strict reader (config.hpp).
add_library(sim_scene STATIC src/scene.cpp src/tessellate.cpp src/cylinder_contact.cpp)
target_include_directories(sim_scene PUBLIC src)
target_link_libraries(sim_scene PUBLIC Eigen3::Eigen PRIVATE workcell_core yaml-cpp)
target_compile_definitions(sim_scene PRIVATE WORKCELL_DEFAULT_MODEL_DIR="${WORKCELL_MODEL_DIR}")

# Cameras: software rasteriser, sensor noise, point clouds, skeleton, LCM image messages.
add_library(sim_camera STATIC src/camera.cpp src/human.cpp)
target_include_directories(sim_camera PUBLIC src)
target_link_libraries(sim_camera PUBLIC sim_scene workcell_lcmtypes_cpp PRIVATE ${OpenCV_LIBS})
target_compile_options(sim_camera PRIVATE -O3)

function(sim_bridge_test name)
  add_executable(${name} test/${name}.cpp)
  target_link_libraries(${name} PRIVATE ${ARGN} GTest::gtest_main)
  target_compile_definitions(${name} PRIVATE WORKCELL_SCENE_DIR="${CMAKE_CURRENT_SOURCE_DIR}/scenes")
  add_test(NAME sim_bridge.${name} COMMAND ${name})
endfunction()

sim_bridge_test(scene_test sim_scene)
sim_bridge_test(camera_test sim_camera)

# The devices and the physics: servo amplifier, drive train, Bullet world.
add_library(sim_devices STATIC src/dsa.cpp src/drive_train.cpp src/physics.cpp src/scaled_contact.cpp
            src/cylinder_algorithm.cpp)
target_include_directories(sim_devices PUBLIC src ${BULLET_INCLUDE_DIRS})
target_link_libraries(sim_devices PUBLIC sim_scene workcell_core workcell_lcmtypes_cpp ${BULLET_LIBRARIES})
target_compile_options(sim_devices PRIVATE -O3)

sim_bridge_test(dsa_test sim_devices)
sim_bridge_test(scaled_contact_test sim_devices)
sim_bridge_test(physics_test sim_devices)
sim_bridge_test(contact_test sim_devices)

add_library(sim_emulator STATIC src/emulator.cpp src/ft_sensor.cpp src/gripper.cpp src/camera_rig.cpp src/faults.cpp)
target_link_libraries(sim_emulator PUBLIC sim_devices sim_camera)
target_compile_options(sim_emulator PRIVATE -O3)

add_executable(sim_bridge src/main.cpp)
target_link_libraries(sim_bridge PRIVATE sim_emulator workcell_command_mac lcm)

sim_bridge_test(emulator_test sim_emulator)
# Fault injection (--faults): the fault file's reader, the lossy link, the sensor faults.
sim_bridge_test(faults_test sim_emulator)
