#include "common.hpp"

#include <algorithm>
#include <atomic>
#include <charconv>
#include <chrono>
#include <cmath>
#include <csignal>
#include <cstdio>
#include <iostream>
#include <memory>
#include <mutex>

#include <fmt/format.h>
#include <pthread.h>
#include <unistd.h>

#include <moldcell/core/atomic_file.hpp>

namespace moldcell::app {
namespace {

std::atomic<bool> g_interrupted{false};
std::atomic<bool> g_verbose{false};

extern "C" void on_sigint(int) {
  g_interrupted.store(true);
}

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
    case ErrorCode::Unsupported:
    case ErrorCode::Io:
      return BadInput;
    case ErrorCode::Device:
    case ErrorCode::Timeout:
      return DeviceFailure;
    case ErrorCode::Cancelled:
      return Interrupted;
    case ErrorCode::Internal:
      return Internal;
  }
  return Internal;
}

int report(const core::Error& error) {
  std::cerr << "moldcell: " << error.message << '\n';
  return exit_code(error.code);
}

int report_usage_error(const CLI::App& root, const CLI::ParseError& error) {
  std::string command = "moldcell";
  for (const CLI::App* app = &root; app;) {
    const auto parsed = app->get_subcommands();
    app = parsed.empty() ? nullptr : parsed.front();
    if (app) command += " " + app->get_name();
  }
  std::string what = error.what();
  std::replace(what.begin(), what.end(), '\n', ' ');
  if (command == "moldcell" && what.find("subcommand is required") != std::string::npos)
    what = "a command is required";
  std::cerr << command << ": " << what << " (see " << command << " --help)\n";
  return BadInput;
}

std::string count(std::size_t n, std::string_view one, std::string_view many) {
  if (n == 1) return fmt::format("1 {}", one);
  if (!many.empty()) return fmt::format("{} {}", n, many);
  const bool es = one.ends_with("ch") || one.ends_with("sh") || one.ends_with("s") || one.ends_with("x");
  return fmt::format("{} {}{}", n, one, es ? "es" : "s");
}

void set_verbose(bool on) {
  g_verbose.store(on);
}
bool verbose() {
  return g_verbose.load();
}

CLI::Validator input_file() {
  return CLI::Validator(
      [](const std::string& path) {
        auto c = core::check_input_file(path);
        return c ? std::string() : c.error().message;
      },
      "FILE");
}

CLI::Validator port_spec() {
  return CLI::Validator(
      [](const std::string& port) {
        auto c = core::check_port(port);
        return c ? std::string() : c.error().message;
      },
      "PORT");
}

CLI::Validator output_file() {
  return CLI::Validator(
      [](const std::string& path) {
        auto c = core::check_output_path(path);
        return c ? std::string() : c.error().message;
      },
      "FILE");
}

CLI::Validator finite_in(double min, double max) {
  return CLI::Validator(
      [min, max](const std::string& text) -> std::string {
        double v = 0;
        const char* b = text.data();
        const char* e = b + text.size();
        if (b < e && *b == '+') ++b;
        const auto r = std::from_chars(b, e, v);
        if (r.ec != std::errc{} || r.ptr != e || !std::isfinite(v) || v < min || v > max)
          return fmt::format("\"{}\" is not a number from {} to {}", text, min, max);
        return {};
      },
      fmt::format("NUMBER in [{} - {}]", min, max));
}

CLI::Validator whole_at_least(long long min) {
  return CLI::Validator(
      [min](const std::string& text) -> std::string {
        long long v = 0;
        const char* b = text.data();
        const char* e = b + text.size();
        if (b < e && *b == '+') ++b;
        const auto r = std::from_chars(b, e, v);
        if (r.ec != std::errc{} || r.ptr != e || v < min)
          return fmt::format("\"{}\" is not a whole number of at least {}", text, min);
        return {};
      },
      fmt::format("INTEGER>={}", min));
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
  return sig == SIGINT ? Interrupted : Ok;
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
  {
    std::lock_guard lock(mutex_);
    end_stage();
  }
  std::signal(SIGINT, SIG_DFL);
}

void TerminalProgress::end_stage() {
  end_line();
  if (stage_.empty()) return;
  // "done" is the end marker some work reports, not a stage of its own.
  if (verbose() && stage_ != "done")
    std::fprintf(stderr, "moldcell: %s: %.1f s\n", stage_.c_str(), now_s() - stage_start_s_);
  done_.push_back(stage_);
  stage_.clear();
}

void TerminalProgress::update(std::string_view stage, double fraction) {
  std::lock_guard lock(mutex_);
  if (stage != stage_) {
    // A stage that already ended keeps its one bar: a late report of it is not drawn again.
    if (std::find(done_.begin(), done_.end(), stage) != done_.end()) return;
    end_stage();
    stage_ = std::string(stage);
    stage_start_s_ = now_s();
    last_permille_ = -1;
  }
  if (!tty_) return;
  // Only stages that run for over a second get a bar.
  if (now_s() - stage_start_s_ < 1.0) return;
  const int permille = static_cast<int>(std::clamp(fraction, 0.0, 1.0) * 1000);
  if (permille <= last_permille_) return;
  last_permille_ = permille;
  constexpr int width = 30;
  const int filled = permille * width / 1000;
  std::fprintf(stderr, "\r%-24.24s [%.*s%*s] %5.1f%%", stage_.c_str(), filled,
               "##############################", width - filled, "", permille / 10.0);
  std::fflush(stderr);
  drawn_ = true;
}

bool TerminalProgress::cancelled() const {
  return g_interrupted.load();
}

void TerminalProgress::finish() {
  std::lock_guard lock(mutex_);
  end_line();
}

void TerminalProgress::end_line() {
  if (drawn_) std::fputc('\n', stderr);
  drawn_ = false;
}

}  // namespace moldcell::app
