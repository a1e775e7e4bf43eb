# libFuzzer targets (clang only), one per parser that reads bytes or files from outside:
# configure a separate build with -DCMAKE_CXX_COMPILER=clang++ -DGYROFUSE_BUILD_FUZZ=ON.
# `cmake/run.sh test` runs each for its share of GYROFUSE_FUZZ_SECONDS; `cmake/run.sh fuzz S`
# runs each for S seconds (tests/fuzz/README.md).
find_package(ZLIB REQUIRED)
find_package(fmt REQUIRED)
find_package(nlohmann_json 3.10 REQUIRED)
find_package(tomlplusplus REQUIRED)

set(GYROFUSE_FUZZ_TARGETS decoder archive csv euroc truth model simspec turntable spec)
list(LENGTH GYROFUSE_FUZZ_TARGETS fuzz_target_count)
math(EXPR fuzz_share "(${GYROFUSE_FUZZ_SECONDS} + ${fuzz_target_count} - 1) / ${fuzz_target_count}")

foreach(name IN LISTS GYROFUSE_FUZZ_TARGETS)
  add_executable(gyrofuse_fuzz_${name} fuzz_${name}.cpp)
  target_link_libraries(gyrofuse_fuzz_${name} PRIVATE gyrofuse::serialio nlohmann_json::nlohmann_json)
  target_compile_options(gyrofuse_fuzz_${name} PRIVATE -fsanitize=fuzzer)
  target_link_options(gyrofuse_fuzz_${name} PRIVATE -fsanitize=fuzzer)
  gyrofuse_target_defaults(gyrofuse_fuzz_${name})
  # New inputs go to the build tree's corpus (libFuzzer writes to the first directory); the
  # checked-in seeds are only read.
  file(MAKE_DIRECTORY ${CMAKE_CURRENT_BINARY_DIR}/corpus/${name})
  add_test(NAME fuzz.${name} COMMAND gyrofuse_fuzz_${name} -max_total_time=${fuzz_share} -timeout=5 -rss_limit_mb=2048
    -seed=1 ${CMAKE_CURRENT_BINARY_DIR}/corpus/${name} ${CMAKE_CURRENT_SOURCE_DIR}/corpus/${name})
endforeach()
target_link_libraries(gyrofuse_fuzz_archive PRIVATE ZLIB::ZLIB)
# spec.toml lives in reports/, whose library needs VTK: the target compiles the three sources
# the spec reader uses (the reader, the metric registry, the statistics it reads from).
target_sources(gyrofuse_fuzz_spec PRIVATE
  ${PROJECT_SOURCE_DIR}/reports/src/spec.cpp
  ${PROJECT_SOURCE_DIR}/reports/src/metrics.cpp
  ${PROJECT_SOURCE_DIR}/reports/src/statistics.cpp)
target_include_directories(gyrofuse_fuzz_spec PRIVATE ${PROJECT_SOURCE_DIR}/reports/include)
target_link_libraries(gyrofuse_fuzz_spec PRIVATE fmt::fmt tomlplusplus::tomlplusplus)
