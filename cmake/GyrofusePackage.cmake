# The Debian package of gyrofuse (cmake/run.sh package): bin/gyrofuse, its private headless VTK in
# /usr/lib/gyrofuse (found through the RUNPATH $ORIGIN/../lib/gyrofuse), the assets, docs, manual
# page, bash completion and, when built, the Python module; Depends computed by dpkg-shlibdeps
# from the binaries, so that only Debian packages are needed on the bench PC.
set(GYROFUSE_PACKAGE_VERSION "${PROJECT_VERSION}")
find_package(Git QUIET)
if(GIT_FOUND AND EXISTS "${PROJECT_SOURCE_DIR}/.git")
  execute_process(COMMAND "${GIT_EXECUTABLE}" -C "${PROJECT_SOURCE_DIR}" rev-parse --short=10 HEAD
    OUTPUT_VARIABLE GYROFUSE_GIT_COMMIT OUTPUT_STRIP_TRAILING_WHITESPACE ERROR_QUIET)
  if(GYROFUSE_GIT_COMMIT)
    set(GYROFUSE_PACKAGE_VERSION "${PROJECT_VERSION}+g${GYROFUSE_GIT_COMMIT}")
  endif()
endif()

set(CPACK_GENERATOR DEB)
set(CPACK_PACKAGE_NAME gyrofuse)
set(CPACK_PACKAGE_VERSION "${GYROFUSE_PACKAGE_VERSION}")
set(CPACK_PACKAGE_DESCRIPTION_SUMMARY "${PROJECT_DESCRIPTION}")
set(CPACK_PACKAGE_CONTACT "gyrofuse developers <gyrofuse@localhost>")
set(CPACK_PACKAGING_INSTALL_PREFIX /usr)
set(CPACK_DEBIAN_FILE_NAME DEB-DEFAULT)
set(CPACK_DEBIAN_PACKAGE_SECTION science)
set(CPACK_DEBIAN_PACKAGE_SHLIBDEPS ON)
# dpkg-shlibdeps follows the binaries' RUNPATH to the private VTK in the package itself, so only
# the Debian libraries become Depends.
if(GYROFUSE_BUILD_PYTHON)
  set(CPACK_DEBIAN_PACKAGE_DEPENDS "python3-numpy")
endif()
set(CPACK_DEBIAN_PACKAGE_DESCRIPTION "Ground support for MEMS gyroscope-array flight boards.
 gyrofuse reads flight boards over serial or USB into a crash-safe raw archive, reprocesses their
 samples with a reference Kalman fusion, and writes noise statistics, calibration, reports and
 checkout verdicts without a display.")
include(CPack)
