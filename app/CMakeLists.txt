# The moldcell executable: one thin file per subcommand (cmd_*.cpp registers itself, see
# common.hpp), linked against every module library that exists.
file(GLOB command_sources CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/cmd_*.cpp)
add_executable(moldcell main.cpp common.cpp ${command_sources})
target_link_libraries(moldcell PRIVATE moldcell::core CLI11::CLI11)
foreach(module planner fabrication devices sim)
  if(TARGET moldcell_${module})
    target_link_libraries(moldcell PRIVATE moldcell_${module})
  endif()
endforeach()
