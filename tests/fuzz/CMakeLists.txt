# libFuzzer targets (clang only), one per parser that reads bytes or files from outside:
# configure a separate build with -DCMAKE_CXX_COMPILER=clang++ -DGYROFUSE_BUILD_FUZZ=ON.
# `cmake/run.sh test` runs each for its share of GYROFUSE_FUZZ_SECONDS; `cmake/run.sh fuzz S`
# runs each for S seconds (tests/fuzz/README.md).
find_package(ZLIB REQUIRED)
find_package(nlohmann_json 3.10 REQUIRED)

set(GYROFUSE_FUZZ_TARGETS decoder archive csv euroc truth model simspec turntable spec)
list(LENGTH GYROFUSE_FUZZ_TARGETS fuzz_target_count)
math(EXPR fuzz_share "(${GYROFUSE_FUZZ_SECONDS} + ${fuzz_target_count} - 1) / ${fuzz_target_count}")

foreach(name IN LISTS GYROFUSE_FUZZ_TARGETS)
  add_executable(gyrofuse_fuzz_${name} fuzz_${name}.cpp)
  target_link_libraries(gyrofuse_fuzz_${name} PRIVATE nlohmann_json::nlohmann_json)
  target_compile_options(gyrofuse_fuzz_${name} PRIVATE -fsanitize=fuzzer)
  target_link_options(gyrofuse_fuzz_${name} PRIVATE -fsanitize=fuzzer)
  gyrofuse_target_defaults(gyrofuse_fuzz_${name})
  # Seeds: seeds/TARGET_seed_corpus.zip, unpacked into the build tree at configure time (a new
  # archive reconfigures); regressions/TARGET/ holds the inputs past runs found, as named files.
  # New inputs go to the build tree's corpus (libFuzzer writes to the first directory).
  set(seed_zip ${CMAKE_CURRENT_SOURCE_DIR}/seeds/${name}_seed_corpus.zip)
  set(seed_dir ${CMAKE_CURRENT_BINARY_DIR}/seeds/${name})
  set_property(DIRECTORY APPEND PROPERTY CMAKE_CONFIGURE_DEPENDS ${seed_zip})
  file(REMOVE_RECURSE ${seed_dir})
  file(ARCHIVE_EXTRACT INPUT ${seed_zip} DESTINATION ${seed_dir})
  set(regressions)
  if(IS_DIRECTORY ${CMAKE_CURRENT_SOURCE_DIR}/regressions/${name})
    set(regressions ${CMAKE_CURRENT_SOURCE_DIR}/regressions/${name})
  endif()
  file(MAKE_DIRECTORY ${CMAKE_CURRENT_BINARY_DIR}/corpus/${name})
  add_test(NAME fuzz.${name} COMMAND gyrofuse_fuzz_${name} -max_total_time=${fuzz_share} -timeout=5 -rss_limit_mb=2048
    -seed=1 ${CMAKE_CURRENT_BINARY_DIR}/corpus/${name} ${seed_dir} ${regressions})
endforeach()
# Each target links the libraries of the parser it steers.
target_link_libraries(gyrofuse_fuzz_decoder PRIVATE gyrofuse::link gyrofuse::formats)
target_link_libraries(gyrofuse_fuzz_archive PRIVATE gyrofuse::link gyrofuse::pipeline ZLIB::ZLIB)
foreach(name IN ITEMS csv euroc truth model simspec turntable)
  target_link_libraries(gyrofuse_fuzz_${name} PRIVATE gyrofuse::formats)
endforeach()
target_link_libraries(gyrofuse_fuzz_spec PRIVATE gyrofuse::verdict)
