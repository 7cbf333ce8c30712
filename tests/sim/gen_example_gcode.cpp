// Writes the bundled example program (examples/gcode/ring.gcode) to stdout.
#include <iostream>

#include "example_program.hpp"

int main() {
  std::cout << moldcell::sim::test::generate_example_program();
  return 0;
}
