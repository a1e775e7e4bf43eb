find_package(CLI11 REQUIRED)
find_package(fmt REQUIRED)
find_package(nlohmann_json 3.10 REQUIRED)

add_executable(gyrofuse
  main.cpp
  inputs.cpp
  cmd_core.cpp
  cmd_calibrate.cpp
  cmd_report.cpp
  cmd_checkout.cpp
  cmd_link.cpp
  cmd_nightly.cpp
  cmd_docs.cpp)
target_link_libraries(gyrofuse PRIVATE gyrofuse::core gyrofuse::link gyrofuse::formats gyrofuse::emulator gyrofuse::pipeline gyrofuse::reports CLI11::CLI11 fmt::fmt nlohmann_json::nlohmann_json util)
target_compile_definitions(gyrofuse PRIVATE
  GYROFUSE_VERSION="${PROJECT_VERSION}"
  GYROFUSE_ASSETS_DIR="${PROJECT_SOURCE_DIR}/assets")
gyrofuse_target_defaults(gyrofuse)

# The manual page and the bash completion, generated from the commands' own definitions.
add_custom_command(OUTPUT gyrofuse.1 gyrofuse.bash
  COMMAND gyrofuse man-page --out ${CMAKE_CURRENT_BINARY_DIR}/gyrofuse.1
  COMMAND gyrofuse bash-completion --out ${CMAKE_CURRENT_BINARY_DIR}/gyrofuse.bash
  DEPENDS gyrofuse
  COMMENT "gyrofuse.1 and its bash completion from the command definitions")
add_custom_target(gyrofuse_docs ALL DEPENDS gyrofuse.1 gyrofuse.bash)

# An installed tree runs from any prefix: bin/gyrofuse finds lib/gyrofuse (the render library and
# a private copy of the headless VTK, which is no Debian package) through its RUNPATH and
# share/gyrofuse (assets) beside itself; every other library is the host's Debian one.
set_target_properties(gyrofuse PROPERTIES INSTALL_RPATH "$ORIGIN/../lib/gyrofuse")
install(TARGETS gyrofuse RUNTIME_DEPENDENCY_SET gyrofuse_private_libs RUNTIME DESTINATION bin)
install(RUNTIME_DEPENDENCY_SET gyrofuse_private_libs
  DIRECTORIES "${GYROFUSE_VTK_PREFIX}/lib" $<TARGET_FILE_DIR:gyrofuse_render>
  POST_INCLUDE_REGEXES "^${GYROFUSE_VTK_PREFIX}/"
  POST_EXCLUDE_REGEXES ".*"
  DESTINATION lib/gyrofuse)
install(DIRECTORY ${PROJECT_SOURCE_DIR}/assets/ DESTINATION share/gyrofuse)
install(DIRECTORY ${PROJECT_SOURCE_DIR}/docs/ DESTINATION share/doc/gyrofuse)
install(FILES ${PROJECT_SOURCE_DIR}/README.md DESTINATION share/doc/gyrofuse)
install(FILES ${CMAKE_CURRENT_BINARY_DIR}/gyrofuse.1 DESTINATION share/man/man1)
install(FILES ${CMAKE_CURRENT_BINARY_DIR}/gyrofuse.bash DESTINATION share/bash-completion/completions RENAME gyrofuse)

