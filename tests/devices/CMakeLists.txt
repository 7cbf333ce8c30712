# devices_tests: framing, parsing, the protocol state machine against scripted transcripts, the
# session against a scripted printer on a real pty, and the workcell. Every test_*.cpp here
# belongs to the binary.
file(GLOB devices_test_sources CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/test_*.cpp)
add_executable(devices_tests ${devices_test_sources})
target_link_libraries(devices_tests PRIVATE moldcell_test_main moldcell::devices fmt::fmt util)
catch_discover_tests(devices_tests)
