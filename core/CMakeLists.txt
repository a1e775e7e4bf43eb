# core: the pure reference fusion engine and noise statistics. Links Eigen only:
# no IO, VTK or libusb header may appear here.
add_library(gyrofuse_core
  src/model.cpp
  src/board.cpp
  src/fusion.cpp
  src/simulator.cpp
  src/allan.cpp
  src/allan_edf.cpp
  src/allan_readings.cpp
  src/identify.cpp
  src/array_checks.cpp
  src/running_allan.cpp
  src/segments.cpp
  src/smoother.cpp
  src/ground_fusion.cpp
  src/thermal.cpp)
add_library(gyrofuse::core ALIAS gyrofuse_core)
target_include_directories(gyrofuse_core PUBLIC include)
target_link_libraries(gyrofuse_core PUBLIC Eigen3::Eigen)
gyrofuse_target_defaults(gyrofuse_core)
