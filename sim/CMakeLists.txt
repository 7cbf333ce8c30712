# sim: a simulated Marlin 2 printer on a pty (protocol, motion and thermal model, faults, record).
add_library(moldcell_sim
  src/faults.cpp
  src/gcode.cpp
  src/motion.cpp
  src/record.cpp
  src/simulator.cpp
)
add_library(moldcell::sim ALIAS moldcell_sim)
target_include_directories(moldcell_sim PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/include PRIVATE src)
target_link_libraries(moldcell_sim PUBLIC moldcell::core PRIVATE Threads::Threads)
