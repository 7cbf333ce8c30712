# One Catch2 binary per module; the include-rule, test-name and format checks.
add_test(NAME include_rules
  COMMAND ${CMAKE_COMMAND} -DROOT=${PROJECT_SOURCE_DIR} -P ${CMAKE_CURRENT_SOURCE_DIR}/check_includes.cmake)

add_test(NAME test_names
  COMMAND ${CMAKE_COMMAND} -DROOT=${PROJECT_SOURCE_DIR} -P ${CMAKE_CURRENT_SOURCE_DIR}/check_test_names.cmake)

add_test(NAME format
  COMMAND ${CMAKE_COMMAND} -DROOT=${PROJECT_SOURCE_DIR} -P ${CMAKE_CURRENT_SOURCE_DIR}/check_format.cmake)

# Every subcommand's --help, bad inputs, bad configs and usage errors: one line, the documented exit code.
add_test(NAME cli_acceptance
  COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/cli_acceptance.sh $<TARGET_FILE:moldcell> ${PROJECT_SOURCE_DIR}
          ${MOLDCELL_MODELS_DIR})

add_library(moldcell_test_main STATIC test_main.cpp)
target_link_libraries(moldcell_test_main PUBLIC Catch2::Catch2)
if(MOLDCELL_SANITIZE)
  # g++ 12 under ASan at -O1 warns inside libstdc++'s <regex> as Catch2's main instantiates it
  # (a false positive of the optimiser); our own code stays -Wall -Wextra clean.
  set_source_files_properties(test_main.cpp PROPERTIES COMPILE_OPTIONS -Wno-maybe-uninitialized)
endif()
target_compile_definitions(moldcell_test_main PUBLIC
  MOLDCELL_MODELS_DIR="${MOLDCELL_MODELS_DIR}"
  MOLDCELL_SOURCE_DIR="${PROJECT_SOURCE_DIR}"
  MOLDCELL_BINARY="$<TARGET_FILE:moldcell>")

set(MOLDCELL_TEST_MODULES "core;planner;fabrication;devices;sim;e2e" CACHE STRING
  "Test folders to build (all by default; narrow it to iterate on one module)")
foreach(module ${MOLDCELL_TEST_MODULES})
  # e2e puts the host (devices) against the simulator (sim); the others test their module.
  set(needs ${module})
  if(module STREQUAL "e2e")
    set(needs devices sim)
  endif()
  moldcell_modules_built(testable ${needs})
  if(testable AND EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/${module}/CMakeLists.txt)
    add_subdirectory(${module})
  endif()
endforeach()
