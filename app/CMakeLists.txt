find_package(CLI11 REQUIRED)
find_package(fmt REQUIRED)
find_package(nlohmann_json 3.10 REQUIRED)

add_executable(gyrofuse
  main.cpp
  inputs.cpp
  cmd_core.cpp
  cmd_calibrate.cpp
  cmd_report.cpp
  cmd_link.cpp
  cmd_nightly.cpp)
target_link_libraries(gyrofuse PRIVATE gyrofuse::core gyrofuse::link gyrofuse::formats gyrofuse::emulator gyrofuse::pipeline gyrofuse::reports CLI11::CLI11 fmt::fmt nlohmann_json::nlohmann_json util)
target_compile_definitions(gyrofuse PRIVATE
  GYROFUSE_VERSION="${PROJECT_VERSION}"
  GYROFUSE_ASSETS_DIR="${PROJECT_SOURCE_DIR}/assets")
gyrofuse_target_defaults(gyrofuse)
