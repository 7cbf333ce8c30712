# bench_workcell_journal: what journalling every acknowledgement costs a workcell of N printers.
add_executable(bench_workcell_journal main.cpp)
target_link_libraries(bench_workcell_journal PRIVATE moldcell::devices fmt::fmt)
