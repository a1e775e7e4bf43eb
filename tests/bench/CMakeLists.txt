find_package(benchmark REQUIRED)
add_executable(gyrofuse_bench bench_fusion.cpp bench_allan.cpp bench_render.cpp bench_decoder.cpp)
target_link_libraries(gyrofuse_bench PRIVATE gyrofuse::core gyrofuse::serialio gyrofuse::render benchmark::benchmark_main)
gyrofuse_target_defaults(gyrofuse_bench)
