add_executable(core_tests
  test_mesh_io.cpp
  test_models.cpp
  test_validate.cpp
  test_repair.cpp
  test_config.cpp
  test_profiles.cpp
  test_bad_corpus.cpp
  test_atomic_file.cpp
  test_render.cpp
  test_cli_robustness.cpp
)
target_link_libraries(core_tests PRIVATE moldcell::core moldcell_test_main)
add_dependencies(core_tests moldcell)
catch_discover_tests(core_tests WORKING_DIRECTORY ${PROJECT_SOURCE_DIR})
