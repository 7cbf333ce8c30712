# bench_validate_shells [SHELLS] [RUNS]: validate() on a mesh of many small closed shells (one nested
# inside another, one sealed void among them): median wall time, and that the nesting was found.
add_executable(bench_validate_shells main.cpp)
target_link_libraries(bench_validate_shells PRIVATE moldcell::core fmt::fmt)
