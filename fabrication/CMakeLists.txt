# fabrication: the slicer (placement, layers, regions, infill, supports, paths), the G-code
# writer and estimate, the PrusaSlicer engine. Clipper is confined to src/ (clipper_util.hpp);
# every source in src/ belongs to the library.
file(GLOB fabrication_sources CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/src/*.cpp)
add_library(moldcell_fabrication ${fabrication_sources})
add_library(moldcell::fabrication ALIAS moldcell_fabrication)
target_include_directories(moldcell_fabrication PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/include PRIVATE src)
target_link_libraries(moldcell_fabrication
  PUBLIC moldcell::core
  PRIVATE fmt::fmt TBB::tbb PkgConfig::POLYCLIPPING)
