# serialio: everything that crosses the process boundary as bytes: the board link,
# the raw archive and the file formats (generic CSV, model.json, simulation specs).
find_package(nlohmann_json 3.10 REQUIRED)
find_package(fmt REQUIRED)
find_package(ZLIB REQUIRED)
find_package(Threads REQUIRED)
find_package(PkgConfig REQUIRED)
pkg_check_modules(LIBUSB REQUIRED IMPORTED_TARGET libusb-1.0)

add_library(gyrofuse_serialio
  src/error.cpp
  src/csv.cpp
  src/model_json.cpp
  src/sim_spec_json.cpp
  src/protocol.cpp
  src/decoder.cpp
  src/archive.cpp
  src/serial.cpp
  src/serial_baud.cpp
  src/link.cpp
  src/usb.cpp
  src/emulator.cpp
  src/capture.cpp
  src/sample_grid.cpp
  src/fuse_file.cpp
  src/smooth_file.cpp
  src/inputs.cpp
  src/playback.cpp
  src/atomic_file.cpp
  src/decode_export.cpp
  src/euroc.cpp
  src/kalibr.cpp)
add_library(gyrofuse::serialio ALIAS gyrofuse_serialio)
target_include_directories(gyrofuse_serialio PUBLIC include)
target_link_libraries(gyrofuse_serialio
  PUBLIC gyrofuse::core nlohmann_json::nlohmann_json
  PRIVATE fmt::fmt ZLIB::ZLIB PkgConfig::LIBUSB Threads::Threads)
gyrofuse_target_defaults(gyrofuse_serialio)
