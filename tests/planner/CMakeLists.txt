# planner tests. The internal headers (edge graph, shortest-path forest, cut complex) are tested
# directly, so planner/src is on the include path.
file(GLOB planner_test_sources CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/test_*.cpp)
add_executable(planner_tests ${planner_test_sources})
target_link_libraries(planner_tests PRIVATE moldcell_planner moldcell_test_main OpenVDB::openvdb)
target_include_directories(planner_tests PRIVATE ${PROJECT_SOURCE_DIR}/planner/src)
add_dependencies(planner_tests moldcell)
catch_discover_tests(planner_tests)
