# reports: HTML/PNG/JSON reports and the jobs behind report, checkout, demo, allan and nightly,
# built from core, the serialio libraries and render; what a report is judged on is in verdict/.
add_subdirectory(verdict)

find_package(nlohmann_json 3.10 REQUIRED)
find_package(fmt REQUIRED)
find_package(OpenSSL REQUIRED)
find_package(tomlplusplus REQUIRED)
find_package(Threads REQUIRED)

gyrofuse_library(reports
  SOURCES
    src/html.cpp
    src/sha256.cpp
    src/references.cpp
    src/fusion_lanes.cpp
    src/ground_lanes.cpp
    src/analyse.cpp
    src/summary_json.cpp
    src/figures.cpp
    src/html_report.cpp
    src/report.cpp
    src/nightly.cpp
    src/nightly_batch.cpp
    src/nightly_slurm.cpp
    src/junit.cpp
    src/workflows.cpp
    src/bench.cpp
    src/bench_page.cpp
    src/allan_report.cpp
    src/live.cpp
    src/thermal_report.cpp
    src/calibration_report.cpp
  PUBLIC gyrofuse::core gyrofuse::verdict gyrofuse::link gyrofuse::formats gyrofuse::pipeline
  PRIVATE gyrofuse::emulator gyrofuse::render nlohmann_json::nlohmann_json fmt::fmt OpenSSL::Crypto tomlplusplus::tomlplusplus
          Threads::Threads)
