find_package(CLI11 REQUIRED)
find_package(fmt REQUIRED)

add_executable(gyrofuse
  main.cpp
  inputs.cpp
  cmd_core.cpp
  cmd_report.cpp)
target_link_libraries(gyrofuse PRIVATE gyrofuse::core gyrofuse::serialio gyrofuse::reports CLI11::CLI11 fmt::fmt)
target_compile_definitions(gyrofuse PRIVATE
  GYROFUSE_VERSION="${PROJECT_VERSION}"
  GYROFUSE_ASSETS_DIR="${PROJECT_SOURCE_DIR}/assets")
gyrofuse_target_defaults(gyrofuse)
