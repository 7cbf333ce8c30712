# bench_planner MODEL... : vertices, tets, per-stage times (median of --runs) and peak memory.
if(TARGET moldcell_planner)
  add_executable(bench_planner bench_planner.cpp)
  target_link_libraries(bench_planner PRIVATE moldcell_planner fmt::fmt)
endif()
