# pipeline: what a command does between its files and core: load any input, grid the samples,
# fuse or smooth a file, export a decoded capture, keep a long working series on disk.
find_package(nlohmann_json 3.10 REQUIRED)
find_package(fmt REQUIRED)

gyrofuse_library(pipeline
  SOURCES
    src/inputs.cpp
    src/sample_grid.cpp
    src/fuse_file.cpp
    src/smooth_file.cpp
    src/decode_export.cpp
    src/calibrate_file.cpp
    src/disk_tape.cpp
    src/slot_store.cpp
  PUBLIC gyrofuse::core gyrofuse::link gyrofuse::formats
  PRIVATE nlohmann_json::nlohmann_json fmt::fmt)
