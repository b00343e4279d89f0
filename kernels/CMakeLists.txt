# workcell_kernels: the numeric kernels of the learning and the grasping code — dynamic time
# warping, coherent point drift's E-step sums, Gaussian mixture regression (the skill model
# rt_controller evaluates at 1 kHz) and the discrete Riccati solver of rt_controller's LQ
# tracking mode — the banded QP solver of trajectory optimisation (CFS and the temporal layer)
# and the header walk of an lcm-logger file (the log index of playback). Apart from workcell_core
# (the robot model): nothing here knows about robots, and the core's users do not link it. Python
# reaches it through workcell._kernels.
add_library(workcell_kernels SHARED
  src/dtw.cpp
  src/cpd.cpp
  src/gmr.cpp
  src/riccati.cpp
  src/banded_qp.cpp
  src/event_log.cpp
)
target_include_directories(workcell_kernels PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/include)
# Eigen: GmrModel's fixed-capacity matrices are in its header. The LCM types (header-only): a
# mixture also configures from its skill_model_t message.
target_link_libraries(workcell_kernels PUBLIC Eigen3::Eigen PRIVATE workcell_lcmtypes_cpp)
# -fno-math-errno: sqrt vectorises (nothing reads errno). -ffp-contract=off: no fused multiply-add,
# so a local cost is the same sum of squares, rounded the same way, as in a plain reference (the
# tests compare costs exactly).
target_compile_options(workcell_kernels PRIVATE -O3 -fno-math-errno -ffp-contract=off)
# -fno-trapping-math: the clamp in CPD's exponential may become a vector max (nothing traps FP).
set_source_files_properties(src/cpd.cpp PROPERTIES COMPILE_OPTIONS "-fno-trapping-math;-ffp-contract=fast")
find_package(Threads REQUIRED)
target_link_libraries(workcell_kernels PRIVATE Threads::Threads)  # cpd_e_step's worker threads

# One gtest executable per kernel.
function(workcell_kernels_test name)
  add_executable(${name} test/${name}.cpp)
  target_link_libraries(${name} PRIVATE workcell_kernels GTest::gtest_main)
  target_include_directories(${name} PRIVATE ${CMAKE_SOURCE_DIR}/core/test)  # allocation_counter.hpp, error_of.hpp
  target_compile_options(${name} PRIVATE -ffp-contract=off)
  add_test(NAME kernels.${name} COMMAND ${name})
endfunction()

workcell_kernels_test(dtw_test)
workcell_kernels_test(cpd_test)
workcell_kernels_test(gmr_test)
workcell_kernels_test(riccati_test)
workcell_kernels_test(banded_qp_test)
workcell_kernels_test(event_log_test)
target_link_libraries(gmr_test PRIVATE workcell_lcmtypes_cpp)  # the skill_model_t form
