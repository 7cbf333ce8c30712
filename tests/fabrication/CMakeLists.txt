# fabrication tests. The internal headers (infill, supports, medial axis, placement) are tested
# directly, so fabrication/src is on the include path; gcode_check and coverage are the tests'
# own, independent readers of what the slicer writes (they share no code with it).
file(GLOB fabrication_test_sources CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/test_*.cpp)
add_executable(fabrication_tests ${fabrication_test_sources} gcode_check.cpp coverage.cpp)
target_link_libraries(fabrication_tests PRIVATE moldcell_fabrication moldcell_test_main TBB::tbb PkgConfig::POLYCLIPPING)
target_include_directories(fabrication_tests PRIVATE ${PROJECT_SOURCE_DIR}/fabrication/src)
add_dependencies(fabrication_tests moldcell)
catch_discover_tests(fabrication_tests WORKING_DIRECTORY ${PROJECT_SOURCE_DIR})
# The casting sheet's tests decode its PNGs with libpng themselves (not through core/render), and
# keep the torus plan and G-code they share in the build tree (remade when moldcell is rebuilt).
find_package(PNG REQUIRED)
target_link_libraries(fabrication_tests PRIVATE PNG::PNG)
target_compile_definitions(fabrication_tests PRIVATE
  MOLDCELL_SHEET_FIXTURE_DIR="${CMAKE_CURRENT_BINARY_DIR}/sheet_fixture")
