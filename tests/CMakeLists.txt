find_package(GTest REQUIRED)
include(GoogleTest)

# One test executable for the whole suite; ctest sees every TEST through gtest_discover_tests.
# test_slurm.cpp first: ctest starts tests in discovery order on a clean build, and its timeout
# test sleeps about 90 s, which then overlaps the rest instead of ending the run.
add_executable(gyrofuse_tests
  test_slurm.cpp
  test_model.cpp
  test_fusion.cpp
  test_coloured.cpp
  test_simulator.cpp
  test_allan.cpp
  test_identify.cpp
  test_csv.cpp
  test_cli.cpp
  test_render.cpp
  scratch_folder.cpp
  test_protocol.cpp
  test_archive.cpp
  test_link.cpp
  test_html.cpp
  test_checkout.cpp
  test_bench.cpp
  test_golden.cpp
  test_nightly.cpp
  test_demo.cpp
  test_onboard.cpp
  test_fuse_file.cpp
  test_allan_ci.cpp
  test_report_stats.cpp
  test_live.cpp
  test_disk.cpp
  test_segments.cpp
  test_board.cpp
  test_smoother.cpp
  test_smoother_lanes.cpp
  test_bounded_memory.cpp
  test_kalibr.cpp
  test_thermal.cpp
  test_sim_spec.cpp
  test_calibration.cpp
  test_calibration_terms.cpp
  test_calibration_report.cpp
  test_install.cpp
  test_refusals.cpp)
find_package(PNG REQUIRED)
find_package(nlohmann_json 3.10 REQUIRED)
find_package(fmt REQUIRED)
target_link_libraries(gyrofuse_tests PRIVATE gyrofuse::core gyrofuse::link gyrofuse::formats gyrofuse::emulator gyrofuse::pipeline gyrofuse::render gyrofuse::reports PNG::PNG nlohmann_json::nlohmann_json fmt::fmt GTest::gtest_main)
target_compile_definitions(gyrofuse_tests PRIVATE
  GYROFUSE_EXE="$<TARGET_FILE:gyrofuse>"
  GYROFUSE_RENDER_LIB="$<TARGET_FILE:gyrofuse_render>"
  GYROFUSE_SOURCE_DIR="${PROJECT_SOURCE_DIR}"
  GYROFUSE_BUILD_DIR="${PROJECT_BINARY_DIR}")
add_dependencies(gyrofuse_tests gyrofuse gyrofuse_docs)
gyrofuse_target_defaults(gyrofuse_tests)
# GCC 12 reports a false -Wrestrict inside std::string at -O3 (GCC bug 105329).
target_compile_options(gyrofuse_tests PRIVATE $<$<CXX_COMPILER_ID:GNU>:-Wno-restrict>)
gtest_discover_tests(gyrofuse_tests DISCOVERY_TIMEOUT 60 PROPERTIES ENVIRONMENT "DISPLAY=")

add_subdirectory(usb)

# The Python module's tests (tests/python, pytest) against the command line of this build.
if(GYROFUSE_BUILD_PYTHON)
  add_test(NAME python.gyrofuse COMMAND /usr/bin/python3 -m pytest -q -p no:cacheprovider ${CMAKE_CURRENT_SOURCE_DIR}/python)
  set_tests_properties(python.gyrofuse PROPERTIES ENVIRONMENT
    "PYTHONPATH=$<TARGET_FILE_DIR:gyrofuse_python>;GYROFUSE_EXE=$<TARGET_FILE:gyrofuse>;GYROFUSE_SOURCE_DIR=${PROJECT_SOURCE_DIR}")
endif()

# The XTCE export read by an independent XTCE interpreter (tests/xtce, pytest, standard library only).
add_test(NAME xtce.reader COMMAND /usr/bin/python3 -m pytest -q -p no:cacheprovider ${CMAKE_CURRENT_SOURCE_DIR}/xtce)
set_tests_properties(xtce.reader PROPERTIES ENVIRONMENT "GYROFUSE_EXE=$<TARGET_FILE:gyrofuse>;GYROFUSE_SOURCE_DIR=${PROJECT_SOURCE_DIR}")

if(GYROFUSE_BUILD_BENCHMARKS)
  add_subdirectory(bench)
endif()
