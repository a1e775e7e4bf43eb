# formats: files in and out (generic CSV, EuRoC, Kalibr, model.json, simulation specs) and the
# board's housekeeping read as a model.
find_package(nlohmann_json 3.10 REQUIRED)
find_package(fmt REQUIRED)

gyrofuse_library(formats
  SOURCES
    src/csv.cpp
    src/euroc.cpp
    src/kalibr.cpp
    src/model_json.cpp
    src/sim_spec_json.cpp
    src/housekeeping_model.cpp
    src/calibration_json.cpp
  PUBLIC gyrofuse::base gyrofuse::core gyrofuse::link nlohmann_json::nlohmann_json
  PRIVATE fmt::fmt)
