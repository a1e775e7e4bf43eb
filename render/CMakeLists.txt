# render: off-screen plots through VTK's OSMesa render window; no X, no DISPLAY.
# The headless VTK is built by cmake/deps.sh into GYROFUSE_VTK_PREFIX.
set(GYROFUSE_VTK_PREFIX "$ENV{GYROFUSE_VTK_PREFIX}" CACHE PATH "Install prefix of the headless VTK")
if(NOT GYROFUSE_VTK_PREFIX)
  set(GYROFUSE_VTK_PREFIX "/var/cache/gyrofuse/vtk-9.1.0-osmesa-r1" CACHE PATH "" FORCE)
endif()
# VTK's FindGLEW must see the OSMesa GLEW it was built against, never the system's GLX one.
set(GLEW_INCLUDE_DIR "${GYROFUSE_VTK_PREFIX}/include" CACHE PATH "OSMesa GLEW headers" FORCE)
set(GLEW_LIBRARY "${GYROFUSE_VTK_PREFIX}/lib/libGLEW_osmesa.so" CACHE FILEPATH "OSMesa GLEW" FORCE)
find_package(VTK 9.1 REQUIRED
  COMPONENTS ChartsCore RenderingContextOpenGL2 RenderingOpenGL2 RenderingFreeType IOImage CommonDataModel
  PATHS "${GYROFUSE_VTK_PREFIX}" NO_DEFAULT_PATH)
find_package(fmt REQUIRED)

add_library(gyrofuse_render SHARED
  src/decimate.cpp
  src/renderer.cpp
  src/figures.cpp)
add_library(gyrofuse::render ALIAS gyrofuse_render)
target_include_directories(gyrofuse_render PUBLIC include)
target_link_libraries(gyrofuse_render PRIVATE gyrofuse::base ${VTK_LIBRARIES} fmt::fmt)
vtk_module_autoinit(TARGETS gyrofuse_render MODULES ${VTK_LIBRARIES})
# In the build tree the binaries find the cached VTK without LD_LIBRARY_PATH; installed, the
# library sits in lib/gyrofuse beside the private copy of the VTK it needs (app/CMakeLists.txt).
set_target_properties(gyrofuse_render PROPERTIES INSTALL_RPATH "$ORIGIN" BUILD_RPATH "${GYROFUSE_VTK_PREFIX}/lib")
gyrofuse_target_defaults(gyrofuse_render)
install(TARGETS gyrofuse_render RUNTIME_DEPENDENCY_SET gyrofuse_private_libs LIBRARY DESTINATION lib/gyrofuse)
