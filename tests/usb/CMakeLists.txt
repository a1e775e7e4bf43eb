# The libusb path under umockdev. A separate executable because every test in it must run with
# umockdev's preload library: CROSSCOMPILING_EMULATOR makes gtest_discover_tests launch each
# test (and the discovery) through umockdev-wrapper.
find_package(GTest REQUIRED)
find_package(PkgConfig REQUIRED)
find_package(fmt REQUIRED)
pkg_check_modules(UMOCKDEV REQUIRED IMPORTED_TARGET umockdev-1.0)
find_program(UMOCKDEV_WRAPPER umockdev-wrapper REQUIRED)

add_executable(gyrofuse_usb_tests test_usb.cpp virtual_usb_board.cpp ../scratch_folder.cpp)
target_link_libraries(gyrofuse_usb_tests PRIVATE gyrofuse::link gyrofuse::emulator gyrofuse::formats gyrofuse::reports PkgConfig::UMOCKDEV fmt::fmt GTest::gtest_main)
target_compile_definitions(gyrofuse_usb_tests PRIVATE
  GYROFUSE_EXE="$<TARGET_FILE:gyrofuse>"
  GYROFUSE_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
add_dependencies(gyrofuse_usb_tests gyrofuse)
gyrofuse_target_defaults(gyrofuse_usb_tests)
set_target_properties(gyrofuse_usb_tests PROPERTIES CROSSCOMPILING_EMULATOR "${UMOCKDEV_WRAPPER}")
gtest_discover_tests(gyrofuse_usb_tests DISCOVERY_TIMEOUT 60)
