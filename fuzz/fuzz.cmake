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

# The folders ask for -O3 on their libraries: under ASan that costs minutes of compile
# (collision_filter.cpp alone: 2.5 min at -O3, 100 s at -O1, 44 s at -O0), and the fuzz build is
# part of a fresh `tools/workcell test`. The project's libraries are compiled -O0: the entry-point
# targets run slower, but their inputs are few and small. The decoders, which the long runs drive
# toward 10^7 executions, are all inside fuzz/ and keep the build type's -O1.
foreach(_dir lcmtypes core kernels rt_controller sim_bridge perception_pcl)
  get_property(_dir_targets DIRECTORY ${_dir} PROPERTY BUILDSYSTEM_TARGETS)
  foreach(_target IN LISTS _dir_targets)
    get_target_property(_type ${_target} TYPE)
    if(_type STREQUAL "INTERFACE_LIBRARY" OR _type STREQUAL "UTILITY")
      continue()
    endif()
    get_target_property(_options ${_target} COMPILE_OPTIONS)
    if(NOT _options)
      set(_options "")
    endif()
    list(REMOVE_ITEM _options -O3)
    list(APPEND _options -O0)
    set_property(TARGET ${_target} PROPERTY COMPILE_OPTIONS ${_options})
  endforeach()
endforeach()

add_subdirectory(fuzz)
