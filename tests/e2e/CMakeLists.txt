# e2e_host_sim_tests: the host (devices) against the simulator (sim) over real ptys. The two
# libraries meet only here and in app/ and bench/.
add_library(moldcell_host_sim_rig STATIC host_sim_rig.cpp)
target_include_directories(moldcell_host_sim_rig PUBLIC ${CMAKE_CURRENT_SOURCE_DIR})
target_link_libraries(moldcell_host_sim_rig PUBLIC moldcell::devices moldcell_sim fmt::fmt)

add_executable(e2e_host_sim_tests test_host_sim.cpp test_host_cli.cpp test_workcell_crash.cpp
  test_workcell_cancel_reconnect.cpp)
target_link_libraries(e2e_host_sim_tests PRIVATE moldcell_test_main moldcell_host_sim_rig)
catch_discover_tests(e2e_host_sim_tests)

# e2e_run_tests: `moldcell run` from a model to printed parts on simulated printers (issue 11).
# They drive the moldcell binary, so building them builds it.
add_executable(e2e_run_tests test_run.cpp)
target_link_libraries(e2e_run_tests PRIVATE moldcell_test_main moldcell_host_sim_rig nlohmann_json::nlohmann_json)
add_dependencies(e2e_run_tests moldcell)
catch_discover_tests(e2e_run_tests)
