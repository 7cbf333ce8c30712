#pragma once
// Progress and cancellation, passed explicitly to long work (OpenVDB's interrupter,
// PrusaSlicer's status callback). Never a global.

#include <atomic>
#include <string_view>

namespace moldcell::core {

class Progress {
 public:
  virtual ~Progress() = default;
  /// A stage starts or advances; fraction in [0, 1] of that stage.
  virtual void update(std::string_view stage, double fraction) = 0;
  /// Polled by long loops; true stops the work with ErrorCode::Cancelled.
  virtual bool cancelled() const { return false; }
};

/// Reports nowhere, never cancels.
class NullProgress final : public Progress {
 public:
  void update(std::string_view, double) override {}
};

/// Reports nowhere; cancels once cancel() was called (from any thread).
class CancelFlag final : public Progress {
 public:
  void update(std::string_view, double) override {}
  bool cancelled() const override { return flag_.load(std::memory_order_relaxed); }
  void cancel() { flag_.store(true, std::memory_order_relaxed); }

 private:
  std::atomic<bool> flag_{false};
};

}  // namespace moldcell::core
