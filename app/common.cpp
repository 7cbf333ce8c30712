#include "common.hpp"

#include <algorithm>
#include <atomic>
#include <chrono>
#include <csignal>
#include <cstdio>
#include <iostream>
#include <memory>
#include <mutex>

#include <pthread.h>
#include <unistd.h>

namespace moldcell::app {
namespace {

std::atomic<bool> g_interrupted{false};

extern "C" void on_sigint(int) { g_interrupted.store(true); }

double now_s() {
  using namespace std::chrono;
  return duration<double>(steady_clock::now().time_since_epoch()).count();
}

struct NamedAdder {
  std::string name;
  CommandAdder adder;
};

std::vector<NamedAdder>& registry() {
  static std::vector<NamedAdder> commands;
  return commands;
}

}  // namespace

CommandRegistration::CommandRegistration(const char* name, CommandAdder adder) {
  registry().push_back({name, adder});
}

std::vector<CommandAdder> registered_commands() {
  auto commands = registry();
  std::sort(commands.begin(), commands.end(), [](const auto& a, const auto& b) { return a.name < b.name; });
  std::vector<CommandAdder> out;
  for (const auto& c : commands) out.push_back(c.adder);
  return out;
}

int exit_code(core::ErrorCode code) {
  using core::ErrorCode;
  switch (code) {
    case ErrorCode::InvalidArgument:
    case ErrorCode::FileNotFound:
    case ErrorCode::Parse:
    case ErrorCode::InvalidMesh:
    case ErrorCode::Unrepairable:
    case ErrorCode::Config:
    case ErrorCode::Unsupported: return BadInput;
    case ErrorCode::Device:
    case ErrorCode::Timeout: return DeviceFailure;
    case ErrorCode::Cancelled: return Interrupted;
    case ErrorCode::Io:
    case ErrorCode::Internal: return Internal;
  }
  return Internal;
}

int report(const core::Error& error) {
  std::cerr << "moldcell: " << error.message << '\n';
  return exit_code(error.code);
}

int run_until_signal(const std::function<int()>& start, const std::function<void()>& stop) {
  sigset_t set;
  sigemptyset(&set);
  sigaddset(&set, SIGINT);
  sigaddset(&set, SIGTERM);
  pthread_sigmask(SIG_BLOCK, &set, nullptr);
  if (const int rc = start(); rc != Ok) return rc;
  int sig = 0;
  sigwait(&set, &sig);
  stop();
  return Ok;
}

std::function<void(const std::string&)> stdout_line_printer() {
  auto mutex = std::make_shared<std::mutex>();
  return [mutex](const std::string& line) {
    std::lock_guard lock(*mutex);
    std::fputs((line + "\n").c_str(), stdout);
    std::fflush(stdout);
  };
}

TerminalProgress::TerminalProgress() : tty_(isatty(STDERR_FILENO) != 0) {
  std::signal(SIGINT, on_sigint);
}

TerminalProgress::~TerminalProgress() {
  finish();
  std::signal(SIGINT, SIG_DFL);
}

void TerminalProgress::update(std::string_view stage, double fraction) {
  if (!tty_) return;
  if (stage != stage_) {
    finish();
    stage_ = std::string(stage);
    stage_start_s_ = now_s();
    last_permille_ = -1;
  }
  // Only stages that run for over a second get a bar.
  if (now_s() - stage_start_s_ < 1.0) return;
  const int permille = static_cast<int>(std::clamp(fraction, 0.0, 1.0) * 1000);
  if (permille == last_permille_) return;
  last_permille_ = permille;
  constexpr int width = 30;
  const int filled = permille * width / 1000;
  std::fprintf(stderr, "\r%-24.24s [%.*s%*s] %5.1f%%", stage_.c_str(), filled,
               "##############################", width - filled, "", permille / 10.0);
  std::fflush(stderr);
  drawn_ = true;
}

bool TerminalProgress::cancelled() const { return g_interrupted.load(); }

void TerminalProgress::finish() {
  if (drawn_) std::fputc('\n', stderr);
  drawn_ = false;
}

}  // namespace moldcell::app
