# workcell._core: the robot model core for Python, numpy in and out.
pybind11_add_module(_core bindings/core_module.cpp)
target_link_libraries(_core PRIVATE workcell_core)
set_target_properties(_core PROPERTIES
  LIBRARY_OUTPUT_DIRECTORY ${WORKCELL_PYTHON_OUT}
  BUILD_RPATH "$<TARGET_FILE_DIR:workcell_core>")

# workcell._kernels: the numeric kernels of the learning and grasping code (DTW, CPD, GMR), numpy in and out.
pybind11_add_module(_kernels bindings/kernels_module.cpp)
target_link_libraries(_kernels PRIVATE workcell_kernels)
set_target_properties(_kernels PROPERTIES
  LIBRARY_OUTPUT_DIRECTORY ${WORKCELL_PYTHON_OUT}
  BUILD_RPATH "$<TARGET_FILE_DIR:workcell_kernels>")

# workcell._ompl: the planner's OMPL baseline (planning_ompl/: RRTConnect + path simplification on the
# core's capsule distances), a thin binding.
pybind11_add_module(_ompl bindings/ompl_module.cpp)
target_link_libraries(_ompl PRIVATE workcell_planning_ompl)
set_target_properties(_ompl PROPERTIES
  LIBRARY_OUTPUT_DIRECTORY ${WORKCELL_PYTHON_OUT}
  BUILD_RPATH "$<TARGET_FILE_DIR:workcell_core>")

# workcell._scene: sim_bridge's scene loader (library sim_scene), so that Python tools read a scene
# exactly as the emulator does; workcell.scene wraps it.
pybind11_add_module(_scene bindings/scene_module.cpp)
target_link_libraries(_scene PRIVATE sim_scene)
set_target_properties(_scene PROPERTIES LIBRARY_OUTPUT_DIRECTORY ${WORKCELL_PYTHON_OUT})
