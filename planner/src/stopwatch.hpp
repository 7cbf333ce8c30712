#pragma once
// Records the wall time of consecutive stages: each lap() ends one stage and starts the next.

#include <chrono>
#include <vector>

#include <moldcell/planner/stage_time.hpp>

namespace moldcell::planner {

class Stopwatch {
 public:
  explicit Stopwatch(std::vector<StageTime>& times) : times_(times) {}
  void lap(const char* stage) {
    const auto now = std::chrono::steady_clock::now();
    times_.push_back({stage, std::chrono::duration<double>(now - last_).count()});
    last_ = now;
  }

 private:
  std::vector<StageTime>& times_;
  std::chrono::steady_clock::time_point last_ = std::chrono::steady_clock::now();
};

}  // namespace moldcell::planner
