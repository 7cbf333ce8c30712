# planner: tetrahedral mold volume (TetGen), parting directions, boundary partition, escape
# paths, membranes, membrane meshing and smoothing, the cut layout outputs.
# CGAL, TetGen and OpenVDB are confined to a few translation units (STYLE.md).
add_library(moldcell_planner
  src/tet_volume.cpp
)
add_library(moldcell::planner ALIAS moldcell_planner)
target_include_directories(moldcell_planner PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/include PRIVATE src)
target_link_libraries(moldcell_planner PUBLIC moldcell::core PRIVATE fmt::fmt)
