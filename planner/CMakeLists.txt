# planner: tetrahedral mold volume (TetGen), parting directions, boundary partition, escape
# paths, membranes, membrane meshing and smoothing, the cut layout outputs.
# CGAL, TetGen and OpenVDB are confined to a few translation units (STYLE.md); every source in
# src/ belongs to the library, so adding a stage touches no CMake file.
file(GLOB planner_sources CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/src/*.cpp)
add_library(moldcell_planner ${planner_sources})
add_library(moldcell::planner ALIAS moldcell_planner)
target_include_directories(moldcell_planner PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/include PRIVATE src)
target_link_libraries(moldcell_planner
  PUBLIC moldcell::core
  PRIVATE fmt::fmt CGAL::CGAL TBB::tbb tet)
