# core: the pure reference fusion engine and noise statistics. Links Eigen, and the base below
# it for the error type only: no IO, VTK or libusb header may appear here.
find_package(Threads REQUIRED)
gyrofuse_library(core
  SOURCES
    src/model.cpp
    src/board.cpp
    src/fusion.cpp
    src/coloured_fusion.cpp
    src/simulator.cpp
    src/allan.cpp
    src/allan_edf.cpp
    src/allan_readings.cpp
    src/identify.cpp
    src/coloured_noise.cpp
    src/array_checks.cpp
    src/running_allan.cpp
    src/segments.cpp
    src/smoother.cpp
    src/ground_fusion.cpp
    src/thermal.cpp
    src/calibration.cpp
    src/calibration_turns.cpp
    src/calibration_relative.cpp
  PUBLIC gyrofuse::base Eigen3::Eigen Threads::Threads)
