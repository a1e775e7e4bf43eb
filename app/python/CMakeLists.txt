# The Python module `gyrofuse` (docs/python.md): bindings of core, the serialio libraries and the
# fusion pipeline for Debian's /usr/bin/python3; it holds no algorithm of its own.
set(Python_EXECUTABLE /usr/bin/python3 CACHE FILEPATH "The interpreter the module is built for (Debian's, with numpy)")
set(PYBIND11_FINDPYTHON ON)
find_package(Python 3.9 REQUIRED COMPONENTS Interpreter Development.Module)
find_package(pybind11 2.6 REQUIRED CONFIG)
find_package(fmt REQUIRED)

pybind11_add_module(gyrofuse_python MODULE
  module.cpp
  bind_allan.cpp
  bind_model.cpp
  bind_fuse.cpp
  bind_io.cpp)
set_target_properties(gyrofuse_python PROPERTIES OUTPUT_NAME gyrofuse)
target_link_libraries(gyrofuse_python PRIVATE gyrofuse::core gyrofuse::link gyrofuse::formats gyrofuse::pipeline fmt::fmt)
target_compile_definitions(gyrofuse_python PRIVATE GYROFUSE_VERSION="${PROJECT_VERSION}" GYROFUSE_ASSETS_DIR="${PROJECT_SOURCE_DIR}/assets")
gyrofuse_target_defaults(gyrofuse_python)
# The type stubs beside the module, so that editors complete it from the build tree too.
add_custom_command(TARGET gyrofuse_python POST_BUILD
  COMMAND ${CMAKE_COMMAND} -E copy_if_different ${CMAKE_CURRENT_SOURCE_DIR}/gyrofuse.pyi $<TARGET_FILE_DIR:gyrofuse_python>/gyrofuse.pyi)

# Debian's interpreter looks in lib/python3/dist-packages under /usr, and in
# lib/python3.X/dist-packages under /usr/local (and any other prefix, with PYTHONPATH).
if(CMAKE_INSTALL_PREFIX STREQUAL "/usr")
  set(GYROFUSE_PYTHON_DIR lib/python3/dist-packages)
else()
  set(GYROFUSE_PYTHON_DIR lib/python${Python_VERSION_MAJOR}.${Python_VERSION_MINOR}/dist-packages)
endif()
install(TARGETS gyrofuse_python LIBRARY DESTINATION ${GYROFUSE_PYTHON_DIR})
install(FILES gyrofuse.pyi DESTINATION ${GYROFUSE_PYTHON_DIR})
