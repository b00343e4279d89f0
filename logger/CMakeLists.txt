# logger: workcell_logger, the project's LCM logger — every log it writes carries its message types
# (a types event on WORKCELL_LOG_TYPES before each type's first message; docs/tools.md). The logic
# (registry, describer, queue and file) is a library with its own tests; src/main.cpp adds LCM.
add_library(logger_core STATIC src/registry.cpp src/describer.cpp src/log_writer.cpp)
target_include_directories(logger_core PUBLIC src)
target_link_libraries(logger_core PUBLIC workcell_lcmtypes_cpp lcm)  # log_types_t's fingerprint; lcm_eventlog
target_compile_options(logger_core PRIVATE -O2)

find_package(Threads REQUIRED)
add_executable(workcell_logger src/main.cpp)
target_include_directories(workcell_logger PRIVATE ${CMAKE_SOURCE_DIR}/core/include)  # workcell/core/arguments.hpp
target_link_libraries(workcell_logger PRIVATE logger_core Threads::Threads)
target_compile_options(workcell_logger PRIVATE -O2)

function(logger_test name)
  add_executable(${name} test/${name}.cpp)
  target_link_libraries(${name} PRIVATE logger_core GTest::gtest_main)
  add_test(NAME logger.${name} COMMAND ${name})
endfunction()

logger_test(registry_test)
logger_test(describer_test)
logger_test(log_writer_test)
