# Per-target defaults for project code: C++20 and warnings as errors.
# Nothing here is global; every project target opts in by calling this.
function(gyrofuse_target_defaults target)
  target_compile_features(${target} PUBLIC cxx_std_20)
  set_target_properties(${target} PROPERTIES CXX_EXTENSIONS OFF)
  target_compile_options(${target} PRIVATE -Wall -Wextra -Wpedantic -Werror)
  if(GYROFUSE_BUILD_FUZZ)
    # fuzzer-no-link: coverage feedback from the libraries too, not only from the fuzz target's
    # own file, or libFuzzer cannot see the parsers it is steering.
    target_compile_options(${target} PRIVATE -fsanitize=address,undefined,fuzzer-no-link -fno-sanitize-recover=undefined
      -fno-omit-frame-pointer -g)
    target_link_options(${target} PUBLIC -fsanitize=address,undefined)
  endif()
endfunction()

# A project library: gyrofuse_<name> with the alias gyrofuse::<name>, its public headers in
# include/, the project defaults, and its dependencies:
#   gyrofuse_library(<name> SOURCES src/a.cpp ... [PUBLIC deps...] [PRIVATE deps...])
function(gyrofuse_library name)
  cmake_parse_arguments(PARSE_ARGV 1 arg "" "" "SOURCES;PUBLIC;PRIVATE")
  add_library(gyrofuse_${name} ${arg_SOURCES})
  add_library(gyrofuse::${name} ALIAS gyrofuse_${name})
  target_include_directories(gyrofuse_${name} PUBLIC include)
  target_link_libraries(gyrofuse_${name} PUBLIC ${arg_PUBLIC} PRIVATE ${arg_PRIVATE})
  gyrofuse_target_defaults(gyrofuse_${name})
  # The Python module is a shared object that links the static libraries in.
  if(GYROFUSE_BUILD_PYTHON)
    set_target_properties(gyrofuse_${name} PROPERTIES POSITION_INDEPENDENT_CODE ON)
  endif()
endfunction()
