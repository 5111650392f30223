# hoverfly — flight software (firmware/, C11 float32), the simulator (sim/, C11 double on MuJoCo) and
# the Python bindings (python/hoverfly: _core, _sim).
#
#   plain CMake (C tests):   cmake -S . -B build/ctest && cmake --build build/ctest && ctest ...
#   scikit-build-core:       pip install .  (SKBUILD is defined: builds hoverfly._core, no tests)
cmake_minimum_required(VERSION 3.18...3.31)

if(SKBUILD)
  project(hoverfly VERSION ${SKBUILD_PROJECT_VERSION} LANGUAGES C CXX)
else()
  project(hoverfly VERSION 0.1.0 LANGUAGES C)
endif()

if(NOT CMAKE_BUILD_TYPE AND NOT CMAKE_CONFIGURATION_TYPES)
  set(CMAKE_BUILD_TYPE Release CACHE STRING "Build type" FORCE)
endif()

# (SKBUILD is "2" under scikit-build-core: turn it into ON/OFF before handing it to option())
if(SKBUILD)
  set(_hoverfly_tests_default OFF)
  set(_hoverfly_python_default ON)
else()
  set(_hoverfly_tests_default ON)
  set(_hoverfly_python_default OFF)
endif()
option(HOVERFLY_BUILD_TESTS "Build the C tests (firmware/tests/test_*.c) and register them with CTest"
       ${_hoverfly_tests_default})
option(HOVERFLY_BUILD_PYTHON "Build the nanobind module hoverfly._core" ${_hoverfly_python_default})

if(HOVERFLY_BUILD_TESTS)
  enable_testing()
endif()

add_subdirectory(firmware)

if(HOVERFLY_BUILD_PYTHON)
  if(NOT CMAKE_CXX_COMPILER_LOADED)
    enable_language(CXX)
  endif()
  set(CMAKE_CXX_STANDARD 17)
  set(CMAKE_CXX_STANDARD_REQUIRED ON)
  set(CMAKE_CXX_EXTENSIONS OFF)
  find_package(Python 3.9 REQUIRED COMPONENTS Interpreter Development.Module)
endif()

# The simulator (sim/: MuJoCo plant, sensor models, closed loop) needs MuJoCo from the `mujoco`
# wheel of the Python interpreter (sim/CMakeLists.txt).
option(HOVERFLY_BUILD_SIM "Build the simulator library (sim/) and, with Python, hoverfly._sim" ON)
if(HOVERFLY_BUILD_SIM)
  add_subdirectory(sim)
endif()

if(HOVERFLY_BUILD_PYTHON)
  if(NOT nanobind_DIR)
    execute_process(
      COMMAND "${Python_EXECUTABLE}" -m nanobind --cmake_dir
      OUTPUT_STRIP_TRAILING_WHITESPACE
      OUTPUT_VARIABLE nanobind_ROOT
      RESULT_VARIABLE _nb_result)
    if(NOT _nb_result EQUAL 0)
      message(FATAL_ERROR "nanobind is not installed for ${Python_EXECUTABLE} (pip install nanobind)")
    endif()
  endif()
  find_package(nanobind CONFIG REQUIRED)

  nanobind_add_module(_core NB_STATIC python/hoverfly/_core.cpp)
  target_link_libraries(_core PRIVATE hoverfly_host hoverfly_fw)
  target_compile_options(_core PRIVATE
    $<$<CXX_COMPILER_ID:GNU,Clang,AppleClang>:-Wall -Wextra -ffp-contract=off -fno-math-errno>)
  install(TARGETS _core LIBRARY DESTINATION hoverfly)

  # the onboard planner (firmware/src/plan), its own small module
  nanobind_add_module(_planner NB_STATIC python/hoverfly/_planner.cpp)
  target_link_libraries(_planner PRIVATE hoverfly_fw)
  target_compile_options(_planner PRIVATE
    $<$<CXX_COMPILER_ID:GNU,Clang,AppleClang>:-Wall -Wextra -ffp-contract=off -fno-math-errno>)
  install(TARGETS _planner LIBRARY DESTINATION hoverfly)

  if(HOVERFLY_BUILD_SIM)
    nanobind_add_module(_sim NB_STATIC python/hoverfly/_sim.cpp)
    target_link_libraries(_sim PRIVATE hoverfly_sim hoverfly_host hoverfly_fw)
    target_compile_options(_sim PRIVATE
      $<$<CXX_COMPILER_ID:GNU,Clang,AppleClang>:-Wall -Wextra -ffp-contract=off -fno-math-errno>)
    # libmujoco.so.<version> lives in the mujoco wheel's package directory
    set_target_properties(_sim PROPERTIES
      BUILD_RPATH "${HOVERFLY_MUJOCO_RPATH}"
      INSTALL_RPATH "${HOVERFLY_MUJOCO_RPATH}")
    target_link_options(_sim PRIVATE "-Wl,-rpath,${HOVERFLY_MUJOCO_RPATH}")
    install(TARGETS _sim LIBRARY DESTINATION hoverfly)
  endif()
endif()
