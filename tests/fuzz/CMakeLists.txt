# libFuzzer target (clang only): configure a separate build with
#   -DCMAKE_CXX_COMPILER=clang++ -DGYROFUSE_BUILD_FUZZ=ON
# cmake/run.sh test does that and runs it for a bounded time.
add_executable(gyrofuse_fuzz_link fuzz_link.cpp)
target_link_libraries(gyrofuse_fuzz_link PRIVATE gyrofuse::serialio)
target_compile_options(gyrofuse_fuzz_link PRIVATE -fsanitize=fuzzer)
target_link_options(gyrofuse_fuzz_link PRIVATE -fsanitize=fuzzer)
gyrofuse_target_defaults(gyrofuse_fuzz_link)
# New inputs go to the build tree's corpus (libFuzzer writes to the first directory); the
# checked-in seeds are only read.
file(MAKE_DIRECTORY ${CMAKE_CURRENT_BINARY_DIR}/corpus)
add_test(NAME fuzz.link COMMAND gyrofuse_fuzz_link -max_total_time=${GYROFUSE_FUZZ_SECONDS} -timeout=5 -rss_limit_mb=2048
  -seed=1 ${CMAKE_CURRENT_BINARY_DIR}/corpus ${CMAKE_CURRENT_SOURCE_DIR}/corpus)
