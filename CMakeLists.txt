cmake_minimum_required(VERSION 3.25)
project(gyrofuse VERSION 0.1.0 DESCRIPTION "Ground-support tool for MEMS gyroscope-array flight boards"
        LANGUAGES C CXX)

option(GYROFUSE_BUILD_TESTS "Build the GoogleTest suite" OFF)
option(GYROFUSE_BUILD_BENCHMARKS "Build the Google Benchmark programs in tests/bench" OFF)
option(GYROFUSE_BUILD_PYTHON "Build the Python module app/python for /usr/bin/python3 (pybind11, numpy)" OFF)
option(GYROFUSE_BUILD_FUZZ "Build only core, serialio, the verdict library and the libFuzzer targets, with ASan and UBSan (clang)" OFF)
set(GYROFUSE_FUZZ_SECONDS 60 CACHE STRING "Time the fuzz test runs, in seconds")

list(APPEND CMAKE_MODULE_PATH "${CMAKE_CURRENT_SOURCE_DIR}/cmake")
include(GyrofuseTarget)

if(NOT CMAKE_BUILD_TYPE AND NOT CMAKE_CONFIGURATION_TYPES)
  set(CMAKE_BUILD_TYPE Release CACHE STRING "Build type" FORCE)
endif()

find_package(Eigen3 3.4 REQUIRED NO_MODULE)

add_subdirectory(core)
add_subdirectory(serialio)
if(GYROFUSE_BUILD_FUZZ)
  add_subdirectory(reports/verdict)
  enable_testing()
  add_subdirectory(tests/fuzz)
  return()
endif()
add_subdirectory(render)
add_subdirectory(reports)
add_subdirectory(app)
if(GYROFUSE_BUILD_PYTHON)
  add_subdirectory(app/python)
endif()

include(GyrofusePackage)

if(GYROFUSE_BUILD_TESTS OR GYROFUSE_BUILD_BENCHMARKS)
  enable_testing()
  add_subdirectory(tests)
endif()
