# bench_stream: host streaming throughput against the simulator over real ptys, paced at the
# baud rate, next to the wire limit; and many printers at once with their CPU cost.
# The host/simulator rig is shared with tests/e2e.
add_executable(bench_stream main.cpp ${PROJECT_SOURCE_DIR}/tests/e2e/host_sim_rig.cpp)
target_include_directories(bench_stream PRIVATE ${PROJECT_SOURCE_DIR}/tests/e2e)
target_link_libraries(bench_stream PRIVATE moldcell::devices moldcell_sim fmt::fmt CLI11::CLI11 Threads::Threads)
