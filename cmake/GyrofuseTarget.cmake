# Per-target defaults for project code: C++20 and warnings as errors.
# Nothing here is global; every project target opts in by calling this.
function(gyrofuse_target_defaults target)
  target_compile_features(${target} PUBLIC cxx_std_20)
  set_target_properties(${target} PROPERTIES CXX_EXTENSIONS OFF)
  target_compile_options(${target} PRIVATE -Wall -Wextra -Wpedantic -Werror)
endfunction()
