# One gtest executable per component of the core.
function(workcell_core_test name)
  add_executable(${name} ${name}.cpp)
  target_link_libraries(${name} PRIVATE workcell_core GTest::gtest_main)
  target_compile_definitions(${name} PRIVATE WORKCELL_MODEL_DIR="${WORKCELL_MODEL_DIR}")
  add_test(NAME core.${name} COMMAND ${name})
endfunction()

workcell_core_test(config_test)
workcell_core_test(model_test)
workcell_core_test(kinematics_test)
workcell_core_test(inverse_kinematics_test)
workcell_core_test(dynamics_test)
workcell_core_test(collision_test)
