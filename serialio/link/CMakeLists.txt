# link: the board link, reusable on its own. Depends on base only, never on core or the formats.
find_package(nlohmann_json 3.10 REQUIRED)
find_package(fmt REQUIRED)
find_package(ZLIB REQUIRED)
find_package(Threads REQUIRED)
find_package(PkgConfig REQUIRED)
pkg_check_modules(LIBUSB REQUIRED IMPORTED_TARGET libusb-1.0)
pkg_check_modules(ZSTD REQUIRED IMPORTED_TARGET libzstd)

gyrofuse_library(link
  SOURCES
    src/protocol.cpp
    src/decoder.cpp
    src/archive.cpp
    src/volume_zstd.cpp
    src/serial.cpp
    src/serial_baud.cpp
    src/link.cpp
    src/usb.cpp
    src/capture.cpp
    src/xtce.cpp
  PUBLIC gyrofuse::base nlohmann_json::nlohmann_json
  PRIVATE fmt::fmt ZLIB::ZLIB PkgConfig::LIBUSB PkgConfig::ZSTD Threads::Threads)
