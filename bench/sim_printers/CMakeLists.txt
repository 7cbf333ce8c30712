# bench_sim_printers: CPU cost and byte pacing of many simulated printers in one process.
add_executable(bench_sim_printers main.cpp)
target_link_libraries(bench_sim_printers PRIVATE moldcell::sim fmt::fmt Threads::Threads)
