# reports: HTML/PNG/JSON reports built from the core, serialio and render libraries.
find_package(nlohmann_json 3.10 REQUIRED)
find_package(fmt REQUIRED)
find_package(OpenSSL REQUIRED)
find_package(tomlplusplus REQUIRED)
find_package(Threads REQUIRED)

add_library(gyrofuse_reports
  src/html.cpp
  src/sha256.cpp
  src/statistics.cpp
  src/references.cpp
  src/fusion_lanes.cpp
  src/ground_lanes.cpp
  src/analyse.cpp
  src/metrics.cpp
  src/summary_json.cpp
  src/figures.cpp
  src/html_report.cpp
  src/report.cpp
  src/spec.cpp
  src/nightly.cpp
  src/nightly_batch.cpp
  src/nightly_slurm.cpp
  src/junit.cpp
  src/workflows.cpp
  src/allan_report.cpp
  src/live.cpp
  src/thermal_report.cpp)
add_library(gyrofuse::reports ALIAS gyrofuse_reports)
target_include_directories(gyrofuse_reports PUBLIC include)
target_link_libraries(gyrofuse_reports
  PUBLIC gyrofuse::core gyrofuse::serialio
  PRIVATE gyrofuse::render nlohmann_json::nlohmann_json fmt::fmt OpenSSL::Crypto tomlplusplus::tomlplusplus Threads::Threads)
gyrofuse_target_defaults(gyrofuse_reports)
