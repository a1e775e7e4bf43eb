# verdict: what a report is judged on, without VTK: the report's data model, its metric registry,
# the statistics the metrics read, and spec.toml with its verdict. The spec fuzz target links it.
find_package(fmt REQUIRED)
find_package(tomlplusplus REQUIRED)

gyrofuse_library(verdict
  SOURCES
    src/statistics.cpp
    src/metrics.cpp
    src/spec.cpp
  PUBLIC gyrofuse::core gyrofuse::link
  PRIVATE fmt::fmt tomlplusplus::tomlplusplus)
