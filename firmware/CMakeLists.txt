# firmware/: the flight software as a static library, the host-only introspection tables, and the
# C tests.

# Flags for every C target here. Bit-identical float32 on every target needs -ffp-contract=off
# (no fused multiply-add) and no -ffast-math, ever (see hf_math.h). -O3 -funroll-loops -flto
# -ffat-lto-objects -fno-ipa-cp are the Cortex-M4 build's (firmware/ports/cortex-m4/Makefile: its images are linked
# with link-time optimisation); the objects here are fat, so the static libraries also link
# without it, as the Python modules and the C tests do. The flight software and the
# host tables are also held to -Wdouble-promotion -Wconversion (float32 stays float32); the tests,
# which compute references in double, are not.
add_library(hoverfly_c_flags INTERFACE)
target_compile_options(hoverfly_c_flags INTERFACE
  $<$<C_COMPILER_ID:GNU,Clang,AppleClang>:
    -O3 -funroll-loops -Wall -Wextra -Werror -Wshadow -ffp-contract=off -fno-math-errno
    -flto=auto -ffat-lto-objects -fno-ipa-cp>)
add_library(hoverfly_c_strict INTERFACE)
target_compile_options(hoverfly_c_strict INTERFACE
  $<$<C_COMPILER_ID:GNU,Clang,AppleClang>:-Wdouble-promotion -Wconversion>)

function(hoverfly_c_target target)
  set_target_properties(${target} PROPERTIES
    C_STANDARD 11
    C_STANDARD_REQUIRED ON
    C_EXTENSIONS OFF             # -std=c11, not gnu11
    POSITION_INDEPENDENT_CODE ON # -fPIC: the static libraries go into the Python module
  )
  target_link_libraries(${target} PRIVATE hoverfly_c_flags)
  if(NOT ARGV1 STREQUAL "TEST")
    target_link_libraries(${target} PRIVATE hoverfly_c_strict)
  endif()
endfunction()

if(CMAKE_C_FLAGS MATCHES "fast-math" OR CMAKE_C_FLAGS_${CMAKE_BUILD_TYPE} MATCHES "fast-math")
  message(FATAL_ERROR "-ffast-math is banned: it breaks bit-identical float32 (see hf_math.h)")
endif()

find_library(HOVERFLY_LIBM m)

# --- the flight software --------------------------------------------------------------------
file(GLOB_RECURSE HOVERFLY_FW_SOURCES CONFIGURE_DEPENDS "${CMAKE_CURRENT_SOURCE_DIR}/src/*.c")
if(NOT HOVERFLY_FW_SOURCES)
  message(FATAL_ERROR "no C sources under ${CMAKE_CURRENT_SOURCE_DIR}/src")
endif()
add_library(hoverfly_fw STATIC ${HOVERFLY_FW_SOURCES})
target_include_directories(hoverfly_fw
  PUBLIC "${CMAKE_CURRENT_SOURCE_DIR}/include"
  PRIVATE "${CMAKE_CURRENT_SOURCE_DIR}/src")
hoverfly_c_target(hoverfly_fw)
if(HOVERFLY_LIBM)
  target_link_libraries(hoverfly_fw PUBLIC ${HOVERFLY_LIBM})
endif()

# --- host-only: name/offset/type tables over the structs (introspect.h) ---------------------
add_library(hoverfly_host STATIC "${CMAKE_CURRENT_SOURCE_DIR}/ports/host/introspect.c")
target_include_directories(hoverfly_host PUBLIC "${CMAKE_CURRENT_SOURCE_DIR}/include")
hoverfly_c_target(hoverfly_host)
if(HOVERFLY_LIBM)
  target_link_libraries(hoverfly_host PUBLIC ${HOVERFLY_LIBM})
endif()

# --- C tests: every tests/test_*.c is one executable and one CTest test ----------------------
if(HOVERFLY_BUILD_TESTS)
  file(GLOB HOVERFLY_TEST_SOURCES CONFIGURE_DEPENDS "${CMAKE_CURRENT_SOURCE_DIR}/tests/test_*.c")
  foreach(src IN LISTS HOVERFLY_TEST_SOURCES)
    get_filename_component(name "${src}" NAME_WE)
    add_executable(${name} "${src}")
    target_include_directories(${name} PRIVATE
      "${CMAKE_CURRENT_SOURCE_DIR}/tests" "${CMAKE_CURRENT_SOURCE_DIR}/src")
    hoverfly_c_target(${name})
    target_link_libraries(${name} PRIVATE hoverfly_fw hoverfly_host)
    add_test(NAME ${name} COMMAND ${name} WORKING_DIRECTORY "${CMAKE_CURRENT_SOURCE_DIR}/tests")
    set_tests_properties(${name} PROPERTIES TIMEOUT 120)
  endforeach()
endif()
