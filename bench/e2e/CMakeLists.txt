# bench_e2e [--runs N] [MODEL...]: `moldcell run` stage times (plan, slice, sheet, mesh to the start
# of printing), medians of --runs, for the bundled example and the dragon.
if(TARGET moldcell)
  add_executable(bench_e2e bench_e2e.cpp)
  target_link_libraries(bench_e2e PRIVATE fmt::fmt nlohmann_json::nlohmann_json)
  target_compile_definitions(bench_e2e PRIVATE MOLDCELL_BINARY="$<TARGET_FILE:moldcell>"
    MOLDCELL_SOURCE_DIR="${PROJECT_SOURCE_DIR}" MOLDCELL_MODELS_DIR="${MOLDCELL_MODELS_DIR}")
  add_dependencies(bench_e2e moldcell)
endif()
