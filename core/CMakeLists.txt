# core: Mesh, mesh IO, validation, repair, config, profiles, logging, the stage value types.
# CGAL and OpenVDB are confined to the repair/validation translation units listed last; libpng to
# render.cpp.
find_package(PNG REQUIRED)
add_library(moldcell_core
  src/error.cpp
  src/config.cpp
  src/log.cpp
  src/profiles.cpp
  src/toolpath.cpp
  src/atomic_file.cpp
  src/mesh.cpp
  src/mesh_io.cpp
  src/topology.cpp
  src/validate.cpp
  src/render.cpp
  # CGAL and OpenVDB translation units (about a minute each to compile)
  src/self_intersections.cpp
  src/repair.cpp
  src/voxel_remesh.cpp
)
add_library(moldcell::core ALIAS moldcell_core)
target_include_directories(moldcell_core PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/include PRIVATE src)
target_link_libraries(moldcell_core
  PUBLIC tl::expected nlohmann_json::nlohmann_json spdlog::spdlog fmt::fmt
  PRIVATE ZLIB::ZLIB CGAL::CGAL TBB::tbb OpenVDB::openvdb PNG::PNG
)
