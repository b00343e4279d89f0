# LCM message types of package `workcell` (the channels that use them: docs/channels.md).
#
# lcm-gen runs at build time, once per .lcm file and language, and again whenever that file
# changes. Outputs:
#   workcell_lcmtypes_cpp     header-only INTERFACE library; #include "workcell/dsa_status_t.hpp"
#   workcell_lcmtypes_python  ${WORKCELL_PYTHON_OUT}/<type>.py, plus the index module
#                             ${WORKCELL_PYTHON_OUT}/lcmtypes.py (workcell.lcmtypes)
#   workcell_lcmtypes_java    ${CMAKE_CURRENT_BINARY_DIR}/workcell_lcmtypes.jar, for lcm-spy
#   lcmtypes.cpp              ctest entry of the C++ round-trip test (test/lcmtypes_test.cpp)
#
# One type per file, and the file is named after the type: the Python index and the tests rely
# on it, and configuring stops if a file breaks the rule.

include(${LCM_USE_FILE})

set(WORKCELL_LCM_TYPES
  pose_t
  joint_trajectory_t
  dsa_command_t
  dsa_status_t
  wrench_t
  gripper_command_t
  gripper_status_t
  controller_command_t
  controller_status_t
  image_t
  depth_image_t
  point_cloud_t
  skeleton_t
  obstacle_t
  obstacle_list_t
  plan_request_t
  plan_result_t
  grasp_candidate_t
  grasp_candidate_list_t
  skill_model_t
  sim_clock_t
  external_wrench_t
  hdd_command_t
  mocap_t
  node_status_t
  phase_label_t
  segmented_object_t
  object_cloud_list_t
  frame_transform_t
  frame_list_t
  truth_body_t
  sim_truth_t
  teleop_target_t
  log_type_t
  log_types_t
)

set(_lcm_files "")
foreach(_type IN LISTS WORKCELL_LCM_TYPES)
  set(_file ${CMAKE_CURRENT_SOURCE_DIR}/${_type}.lcm)
  if(NOT EXISTS ${_file})
    message(FATAL_ERROR "lcmtypes: ${_type}.lcm is listed but does not exist")
  endif()
  file(READ ${_file} _text)
  string(REGEX REPLACE "//[^\n]*" "" _text "${_text}")
  string(REGEX MATCHALL "struct[ \t\r\n]+[A-Za-z_][A-Za-z0-9_]*" _structs "${_text}")
  string(REGEX MATCH "package[ \t\r\n]+[A-Za-z_][A-Za-z0-9_.]*" _package "${_text}")
  if(NOT _structs STREQUAL "struct ${_type}" OR NOT _package STREQUAL "package workcell")
    message(FATAL_ERROR
      "lcmtypes: ${_type}.lcm must declare `package workcell;` and exactly one `struct ${_type}`")
  endif()
  list(APPEND _lcm_files ${_file})
endforeach()
# lcm_wrap_types reads the files while configuring (for the names of the outputs): configure again
# when one changes, so that a renamed or added struct is picked up. Content changes alone only
# re-run lcm-gen, through the DEPENDS of its build commands.
set_property(DIRECTORY APPEND PROPERTY CMAKE_CONFIGURE_DEPENDS ${_lcm_files})

# --- C++: header-only ----------------------------------------------------------------------------
set(_cpp_dir ${CMAKE_CURRENT_BINARY_DIR}/cpp)
lcm_wrap_types(CPP_HEADERS _cpp_headers CPP11 DESTINATION ${_cpp_dir} ${_lcm_files})
# Each header's decoder gets its array counts bounded by the bytes left in the packet, as part of
# the same build step as lcm-gen (bound_array_counts.py says why).
foreach(_type IN LISTS WORKCELL_LCM_TYPES)
  add_custom_command(OUTPUT ${_cpp_dir}/workcell/${_type}.hpp APPEND
    COMMAND ${Python_EXECUTABLE} ${CMAKE_CURRENT_SOURCE_DIR}/bound_array_counts.py ${_cpp_dir}/workcell/${_type}.hpp
    DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/bound_array_counts.py)
endforeach()
lcm_add_library(workcell_lcmtypes_cpp CPP ${_cpp_headers})
# The generated headers, and the hand-written helpers beside them (workcell/packet_decoder.hpp).
target_include_directories(workcell_lcmtypes_cpp INTERFACE ${_cpp_dir} ${CMAKE_CURRENT_SOURCE_DIR}/include)
target_link_libraries(workcell_lcmtypes_cpp INTERFACE lcm)

# --- Python: modules straight into the package folder of the build ---------------------------------
# lcm-gen writes <ppath>/workcell/<type>.py, so ppath is the parent of WORKCELL_PYTHON_OUT.
get_filename_component(_py_root ${WORKCELL_PYTHON_OUT} DIRECTORY)
get_filename_component(_py_pkg ${WORKCELL_PYTHON_OUT} NAME)
if(NOT _py_pkg STREQUAL "workcell")
  message(FATAL_ERROR "lcmtypes: WORKCELL_PYTHON_OUT must end in /workcell (is ${WORKCELL_PYTHON_OUT})")
endif()
lcm_wrap_types(PYTHON_SOURCES _py_sources DESTINATION ${_py_root} ${_lcm_files})
foreach(_type IN LISTS WORKCELL_LCM_TYPES)
  add_custom_command(OUTPUT ${WORKCELL_PYTHON_OUT}/${_type}.py APPEND
    COMMAND ${Python_EXECUTABLE} ${CMAKE_CURRENT_SOURCE_DIR}/bound_array_counts.py ${WORKCELL_PYTHON_OUT}/${_type}.py
    DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/bound_array_counts.py)
endforeach()
# lcm_wrap_types also writes an __init__.py for the package (at configure time). Remove it: the
# package is python/workcell/__init__.py, which adds this folder to its __path__. Without an
# __init__.py this folder can never shadow the source package, whatever the order on sys.path.
set(_lcm_init ${WORKCELL_PYTHON_OUT}/__init__.py)
file(REMOVE ${_lcm_init})
list(REMOVE_ITEM _py_sources ${_lcm_init})

# The index module workcell.lcmtypes. lcm-gen's Python code refers to a nested type as
# `workcell.pose_t` and calls it, so the package attribute must be the class, not the module:
# importing the index binds every class onto the package (what lcm's own __init__.py would do).
list(JOIN WORKCELL_LCM_TYPES "\",\n    \"" _type_lines)
set(WORKCELL_LCM_TYPE_TUPLE "(\n    \"${_type_lines}\",\n)")
# Written next to the modules only when they are built (a configured but unbuilt tree must not
# offer an index whose modules are missing).
set(_py_index_staged ${CMAKE_CURRENT_BINARY_DIR}/python/lcmtypes.py)
file(CONFIGURE OUTPUT ${_py_index_staged} @ONLY CONTENT [==[
"""The LCM message types of package workcell (generated by lcmtypes/CMakeLists.txt).

Importing this module imports every generated type module and binds each class onto the package,
so that `workcell.pose_t` is the class: lcm-gen's code for types with nested members (for example
obstacle_t, which holds a pose_t) calls `workcell.pose_t()` and needs exactly that. After it,
`from workcell import dsa_command_t` gives the class.

    TYPES           {name: class} for every type
    BY_FINGERPRINT  {8-byte LCM fingerprint: class}
    decode(data, expected=None)
                    strict decode of any workcell message, see its docstring
"""
import importlib as _importlib
import io as _io
import struct as _struct

import workcell as _package

TYPE_NAMES = @WORKCELL_LCM_TYPE_TUPLE@

TYPES = {}
for _name in TYPE_NAMES:
    _cls = getattr(_importlib.import_module("workcell." + _name), _name)
    TYPES[_name] = _cls
    globals()[_name] = _cls
    setattr(_package, _name, _cls)
del _name, _cls

BY_FINGERPRINT = {cls._get_packed_fingerprint(): cls for cls in TYPES.values()}


class _ExactReader(_io.BytesIO):
    """A packet buffer whose read(n) refuses to return fewer than n bytes."""

    def read(self, size=-1):
        chunk = super().read(size)
        if size is not None and size >= 0 and len(chunk) != size:
            raise ValueError("packet ends early")
        return chunk


def decode(data, expected=None):
    """Decode one encoded workcell message, refusing anything but a complete, exact packet.

    The type is found from the fingerprint (the first 8 bytes); with `expected` (a class) any
    other type is refused. Raises ValueError for an unknown or unexpected fingerprint, a truncated
    packet and trailing bytes. lcm-gen's own `<type>.decode` checks the fingerprint but not the
    length: cut inside its last string or byte array, it returns the shorter value, and cut
    elsewhere it raises struct.error. This one reads through a buffer that refuses short reads.
    """
    data = bytes(data)
    cls = BY_FINGERPRINT.get(data[:8])
    if cls is None:
        raise ValueError("not a workcell message (unknown fingerprint %s)" % data[:8].hex())
    if expected is not None and cls is not expected:
        raise ValueError("expected %s, got a %s packet" % (expected.__name__, cls.__name__))
    buf = _ExactReader(data)
    buf.seek(8)
    try:
        msg = cls._decode_one(buf)
    except (ValueError, _struct.error) as error:
        raise ValueError("truncated or corrupt %s packet of %d bytes: %s"
                         % (cls.__name__, len(data), error)) from None
    if buf.tell() != len(data):
        raise ValueError("%d bytes after the end of a %s packet"
                         % (len(data) - buf.tell(), cls.__name__))
    return msg


__all__ = list(TYPE_NAMES) + ["TYPE_NAMES", "TYPES", "BY_FINGERPRINT", "decode"]
]==])
add_custom_command(
  OUTPUT ${WORKCELL_PYTHON_OUT}/lcmtypes.py
  COMMAND ${CMAKE_COMMAND} -E copy ${_py_index_staged} ${WORKCELL_PYTHON_OUT}/lcmtypes.py
  DEPENDS ${_py_index_staged} ${_py_sources}
  COMMENT "Writing the index module workcell.lcmtypes")
add_custom_target(workcell_lcmtypes_python ALL DEPENDS ${_py_sources} ${WORKCELL_PYTHON_OUT}/lcmtypes.py)

# --- Java: a jar for lcm-spy ---------------------------------------------------------------------
find_package(Java 1.8 COMPONENTS Development)
if(Java_Development_FOUND)
  include(UseJava)
  set(_java_dir ${CMAKE_CURRENT_BINARY_DIR}/java)
  lcm_wrap_types(JAVA_SOURCES _java_sources DESTINATION ${_java_dir} ${_lcm_files})
  # lcm-spy decodes untrusted packets too: the same bounds on its allocations.
  foreach(_type IN LISTS WORKCELL_LCM_TYPES)
    add_custom_command(OUTPUT ${_java_dir}/workcell/${_type}.java APPEND
      COMMAND ${Python_EXECUTABLE} ${CMAKE_CURRENT_SOURCE_DIR}/bound_array_counts.py ${_java_dir}/workcell/${_type}.java
      DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/bound_array_counts.py)
  endforeach()
  set(CMAKE_JAVA_COMPILE_FLAGS -nowarn -encoding UTF-8)
  add_jar(workcell_lcmtypes_java
    SOURCES ${_java_sources}
    INCLUDE_JARS lcm-java
    OUTPUT_NAME workcell_lcmtypes
    OUTPUT_DIR ${CMAKE_CURRENT_BINARY_DIR})
else()
  message(WARNING "lcmtypes: no Java compiler (javac) found; workcell_lcmtypes.jar is not built")
endif()

# --- Tests ---------------------------------------------------------------------------------------
add_executable(lcmtypes_test test/lcmtypes_test.cpp)
target_link_libraries(lcmtypes_test PRIVATE workcell_lcmtypes_cpp GTest::gtest_main)
add_test(NAME lcmtypes.cpp COMMAND lcmtypes_test)
