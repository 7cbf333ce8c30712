# bench_slicer MODEL... : our slicer (the moldcell binary, as a child) against PrusaSlicer (the
# optional external engine) on the same settings: wall time, peak memory, G-code size, print-time
# estimate and filament, median of --runs, interleaved.
if(TARGET moldcell_fabrication)
  add_executable(bench_slicer main.cpp)
  target_link_libraries(bench_slicer PRIVATE moldcell_fabrication fmt::fmt)
  target_compile_definitions(bench_slicer PRIVATE MOLDCELL_BINARY="$<TARGET_FILE:moldcell>"
                                                  MOLDCELL_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
  add_dependencies(bench_slicer moldcell)
endif()
