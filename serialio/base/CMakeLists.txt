# base: below every other library, core included (core throws its Error). No project dependency.
find_package(fmt REQUIRED)

gyrofuse_library(base
  SOURCES
    src/error.cpp
    src/atomic_file.cpp
    src/tables.cpp
    src/markup.cpp
    src/utc.cpp
  PRIVATE fmt::fmt)
# Linked into the shared render library too.
set_target_properties(gyrofuse_base PROPERTIES POSITION_INDEPENDENT_CODE ON)
