# C++ side of the vs3d vision bridge: a static library over ViSP 3.5 (+ OpenCV 4.6).
#
# Built by build.rs through the `cmake` crate when the `vision` cargo feature is on; build.rs
# passes CXXBRIDGE_INCLUDE_DIR (the cxx-generated headers: rust/cxx.h and
# vs3d/src/vision/ffi.rs.h). Besides libvs3d_cpp.a this installs share/vs3d_link_libs.txt: the
# absolute paths of every library the ViSP modules we use need (transitive closure of the
# imported targets' INTERFACE_LINK_LIBRARIES), one per line, which build.rs turns into
# cargo:rustc-link-* lines.
cmake_minimum_required(VERSION 3.16)
project(vs3d_cpp LANGUAGES CXX)

set(CMAKE_CXX_STANDARD 17)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
# Linked into Rust test binaries and executables, which are PIE.
set(CMAKE_POSITION_INDEPENDENT_CODE ON)

set(VS3D_VISP_MODULES visp_core visp_io visp_klt visp_robot visp_vision visp_visual_features visp_vs)
find_package(VISP REQUIRED COMPONENTS ${VS3D_VISP_MODULES})
if(VISP_VERSION_STRING VERSION_LESS 3.5)
  message(FATAL_ERROR "vs3d needs ViSP >= 3.5, found ${VISP_VERSION_STRING}")
endif()

if(NOT CXXBRIDGE_INCLUDE_DIR)
  message(FATAL_ERROR "CXXBRIDGE_INCLUDE_DIR is not set (build this through cargo --features vision)")
endif()

file(GLOB VS3D_CPP_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/src/*.cpp)
add_library(vs3d_cpp STATIC ${VS3D_CPP_SOURCES})
target_include_directories(vs3d_cpp
  PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/include
  PRIVATE ${CXXBRIDGE_INCLUDE_DIR} ${CMAKE_CURRENT_SOURCE_DIR}/src ${VISP_INCLUDE_DIRS})
target_link_libraries(vs3d_cpp PUBLIC ${VISP_LIBRARIES})
target_compile_options(vs3d_cpp PRIVATE -Wall -Wextra -Wno-deprecated-copy -Wno-unused-parameter)

# --- The link line for cargo: resolve imported targets to files, transitively. ---------------
set(VS3D_LINK_FILES "")
set(VS3D_SEEN_TARGETS "")
function(vs3d_collect item)
  if(TARGET ${item})
    list(FIND VS3D_SEEN_TARGETS ${item} _seen)
    if(NOT _seen EQUAL -1)
      return()
    endif()
    list(APPEND VS3D_SEEN_TARGETS ${item})
    set(VS3D_SEEN_TARGETS "${VS3D_SEEN_TARGETS}" PARENT_SCOPE)
    get_target_property(_loc ${item} IMPORTED_LOCATION_RELEASE)
    if(NOT _loc)
      get_target_property(_loc ${item} IMPORTED_LOCATION)
    endif()
    if(_loc)
      list(APPEND VS3D_LINK_FILES ${_loc})
    endif()
    get_target_property(_deps ${item} INTERFACE_LINK_LIBRARIES)
    if(_deps)
      foreach(_d ${_deps})
        vs3d_collect(${_d})
      endforeach()
    endif()
  elseif(IS_ABSOLUTE "${item}")
    list(APPEND VS3D_LINK_FILES ${item})
  elseif(NOT "${item}" STREQUAL "")
    # A bare library name (e.g. "m"): let the linker search for it.
    list(APPEND VS3D_LINK_FILES "-l${item}")
  endif()
  set(VS3D_LINK_FILES "${VS3D_LINK_FILES}" PARENT_SCOPE)
  set(VS3D_SEEN_TARGETS "${VS3D_SEEN_TARGETS}" PARENT_SCOPE)
endfunction()
foreach(_m ${VISP_LIBRARIES})
  vs3d_collect(${_m})
endforeach()
list(REMOVE_DUPLICATES VS3D_LINK_FILES)
string(REPLACE ";" "\n" _lines "${VS3D_LINK_FILES}")
file(WRITE ${CMAKE_CURRENT_BINARY_DIR}/vs3d_link_libs.txt "${_lines}\n")

install(TARGETS vs3d_cpp ARCHIVE DESTINATION lib)
install(FILES ${CMAKE_CURRENT_BINARY_DIR}/vs3d_link_libs.txt DESTINATION share)
