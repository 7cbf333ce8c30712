# Fails when a Catch2 test name holds a ';': catch_discover_tests splits names there, and ctest
# then runs the halves with filters that match nothing and reports them passed.
file(GLOB_RECURSE sources ${ROOT}/tests/*.cpp)
set(bad "")
foreach(source ${sources})
  file(STRINGS ${source} cases REGEX "TEST_CASE\\(\"[^\"]*;")
  foreach(line ${cases})
    string(APPEND bad "  ${source}: ${line}\n")
  endforeach()
endforeach()
if(bad)
  message(FATAL_ERROR "test names with ';' (ctest would not run them):\n${bad}")
endif()
