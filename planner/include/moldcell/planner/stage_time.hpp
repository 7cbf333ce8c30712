#pragma once
// Wall time of one stage of the planner, for the reports and benchmarks.

#include <string>

namespace moldcell::planner {

struct StageTime {
  std::string stage;
  double seconds = 0;
};

}  // namespace moldcell::planner
