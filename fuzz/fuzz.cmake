# The libFuzzer build, included by the top-level CMakeLists.txt when WORKCELL_FUZZ is on (and then
# nothing else is configured there). fuzz/README.md says what is fuzzed and how to run it.
#
# Everything compiled here is instrumented for coverage (-fsanitize=fuzzer-no-link) and checked by
# AddressSanitizer and UndefinedBehaviorSanitizer; a UBSan report aborts like an ASan one
# (-fno-sanitize-recover), so libFuzzer keeps it as a crash. Only the executables in fuzz/ link
# libFuzzer's driver (-fsanitize=fuzzer). `tools/workcell fuzz` configures this with clang-14 in a
# build directory of its own (build-fuzz/): the main build stays gcc, uninstrumented.
if(NOT CMAKE_CXX_COMPILER_ID STREQUAL "Clang")
  message(FATAL_ERROR "fuzz: libFuzzer needs clang (configure with CC=clang-14 CXX=clang++-14); got ${CMAKE_CXX_COMPILER_ID}")
endif()

set(WORKCELL_SANITIZERS -fsanitize=address,undefined -fno-sanitize-recover=undefined)
# Line tables are enough for symbolised sanitizer stacks, and compile much faster than full -g.
add_compile_options(-fsanitize=fuzzer-no-link ${WORKCELL_SANITIZERS} -fno-omit-frame-pointer -gline-tables-only)
add_link_options(${WORKCELL_SANITIZERS})

# Only the folders whose libraries the targets link; each defines more (its tests, its process), but
# the fuzz build builds the target `fuzz_targets` only, so those are never compiled.
add_subdirectory(lcmtypes)
add_subdirectory(core)
add_subdirectory(kernels)
add_subdirectory(rt_controller)
add_subdirectory(sim_bridge)
add_subdirectory(perception_pcl)

# The folders ask for -O3 on their libraries: for the fuzz build, that costs minutes of compile
# (collision_filter.cpp alone takes 2.5 min under ASan at -O3) for little more speed of the fuzzing.
# Their targets get the build type's level instead.
foreach(_dir lcmtypes core kernels rt_controller sim_bridge perception_pcl)
  get_property(_dir_targets DIRECTORY ${_dir} PROPERTY BUILDSYSTEM_TARGETS)
  foreach(_target IN LISTS _dir_targets)
    get_target_property(_options ${_target} COMPILE_OPTIONS)
    if(_options)
      list(REMOVE_ITEM _options -O3)
      set_property(TARGET ${_target} PROPERTY COMPILE_OPTIONS ${_options})
    endif()
  endforeach()
endforeach()

add_subdirectory(fuzz)
