# workcell_core: the robot model shared by rt_controller, sim_bridge and Python (workcell._core).

# tinyxml2 (URDF parsing) from the system — Debian's libtinyxml2-dev — and never from
# CMAKE_PREFIX_PATH: the build puts the pin wheel's cmeel.prefix there for the benchmark, and that
# prefix ships another tinyxml2 (another soname, another ABI) that the core must not depend on. So
# no find_package(tinyxml2) (its tinyxml2_DIR would come from CMAKE_PREFIX_PATH first, and stay in
# the cache): the library and header are looked up in the system prefixes only (/usr/local, /usr;
# lib/<multiarch> through CMAKE_LIBRARY_ARCHITECTURE), and the header's major version must match
# the library's soname.
set(_workcell_system_only NO_PACKAGE_ROOT_PATH NO_CMAKE_PATH NO_CMAKE_ENVIRONMENT_PATH NO_SYSTEM_ENVIRONMENT_PATH)
find_path(WORKCELL_TINYXML2_INCLUDE_DIR tinyxml2.h ${_workcell_system_only}
  DOC "tinyxml2.h of the system's tinyxml2 (libtinyxml2-dev)")
find_library(WORKCELL_TINYXML2_LIBRARY NAMES tinyxml2 ${_workcell_system_only}
  DOC "the system's libtinyxml2.so (libtinyxml2-dev)")
if(NOT WORKCELL_TINYXML2_INCLUDE_DIR OR NOT WORKCELL_TINYXML2_LIBRARY)
  message(FATAL_ERROR "workcell_core: the system's tinyxml2 was not found (header: ${WORKCELL_TINYXML2_INCLUDE_DIR}, "
                      "library: ${WORKCELL_TINYXML2_LIBRARY}); install libtinyxml2-dev (tools/workcell setup does)")
endif()
file(STRINGS "${WORKCELL_TINYXML2_INCLUDE_DIR}/tinyxml2.h" _tx2_major REGEX "TIXML2_MAJOR_VERSION *= *[0-9]+")
string(REGEX REPLACE ".*= *([0-9]+).*" "\\1" _tx2_major "${_tx2_major}")
get_filename_component(_tx2_real "${WORKCELL_TINYXML2_LIBRARY}" REALPATH)
if(NOT _tx2_real MATCHES "\\.so\\.${_tx2_major}(\\.|$)")
  message(FATAL_ERROR "workcell_core: tinyxml2.h in ${WORKCELL_TINYXML2_INCLUDE_DIR} (version ${_tx2_major}) does not "
                      "match ${_tx2_real}")
endif()
message(STATUS "workcell_core: tinyxml2 ${_tx2_major} from ${_tx2_real}")
add_library(workcell_tinyxml2 INTERFACE)
target_link_libraries(workcell_tinyxml2 INTERFACE "${WORKCELL_TINYXML2_LIBRARY}")
# Only when it is not a default include directory (adding /usr/include would reorder the search).
if(NOT WORKCELL_TINYXML2_INCLUDE_DIR IN_LIST CMAKE_CXX_IMPLICIT_INCLUDE_DIRECTORIES)
  target_include_directories(workcell_tinyxml2 SYSTEM INTERFACE "${WORKCELL_TINYXML2_INCLUDE_DIR}")
endif()

add_library(workcell_core SHARED
  src/config.cpp
  src/model.cpp
  src/urdf.cpp
  src/kinematics.cpp
  src/dynamics.cpp
  src/inverse_kinematics.cpp
  src/collision.cpp
  src/batch_collision.cpp
)
target_include_directories(workcell_core PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/include)
target_link_libraries(workcell_core PUBLIC Eigen3::Eigen yaml-cpp PRIVATE workcell_tinyxml2)
target_compile_definitions(workcell_core PRIVATE WORKCELL_DEFAULT_MODEL_DIR="${WORKCELL_MODEL_DIR}")
target_compile_options(workcell_core PRIVATE -O3)

# The command key and its HMAC (include/workcell/core/command_mac.hpp): a library of its own, so
# that only the processes that sign or check commands link OpenSSL's libcrypto (libssl-dev).
find_package(OpenSSL REQUIRED COMPONENTS Crypto)
add_library(workcell_command_mac STATIC src/command_mac.cpp)
target_include_directories(workcell_command_mac PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/include)
target_link_libraries(workcell_command_mac PUBLIC OpenSSL::Crypto)
set_target_properties(workcell_command_mac PROPERTIES POSITION_INDEPENDENT_CODE ON)
target_compile_options(workcell_command_mac PRIVATE -O3)

add_subdirectory(test)
