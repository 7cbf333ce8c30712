#pragma once
// Runs the moldcell binary as a child process for the CLI's end-to-end tests.

#include <fcntl.h>
#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include <chrono>
#include <filesystem>
#include <fstream>
#include <iterator>
#include <map>
#include <string>
#include <thread>
#include <vector>

namespace moldcell::e2e {

// Starts `moldcell args...` in its own process group with stdout/stderr to `log` and stdin from
// `input` (never the test runner's terminal); returns its pid.
inline pid_t spawn(const std::vector<std::string>& args, const std::filesystem::path& log,
                   const std::string& input = "/dev/null") {
  const pid_t pid = fork();
  if (pid == 0) {
    const int fd = ::open(log.c_str(), O_WRONLY | O_CREAT | O_APPEND, 0644);
    const int in = ::open(input.c_str(), O_RDONLY);
    dup2(in, 0);
    dup2(fd, 1);
    dup2(fd, 2);
    setpgid(0, 0);
    std::vector<char*> argv{const_cast<char*>(MOLDCELL_BINARY)};
    for (const auto& a : args) argv.push_back(const_cast<char*>(a.c_str()));
    argv.push_back(nullptr);
    execv(MOLDCELL_BINARY, argv.data());
    _exit(127);
  }
  return pid;
}

// Waits for `pid` up to `timeout_s`; returns its exit status (128 + the signal when a signal
// ended it), or -1 after killing it on timeout.
inline int wait_exit(pid_t pid, double timeout_s) {
  const auto end = std::chrono::steady_clock::now() + std::chrono::duration<double>(timeout_s);
  while (std::chrono::steady_clock::now() < end) {
    int status = 0;
    if (waitpid(pid, &status, WNOHANG) == pid)
      return WIFEXITED(status) ? WEXITSTATUS(status) : 128 + WTERMSIG(status);
    std::this_thread::sleep_for(std::chrono::milliseconds(20));
  }
  kill(pid, SIGKILL);
  waitpid(pid, nullptr, 0);
  return -1;
}

// The whole text of a child's log (empty when there is none).
inline std::string slurp(const std::filesystem::path& p) {
  std::ifstream in(p);
  return std::string(std::istreambuf_iterator<char>(in), {});
}

// The simulated printers of a workcell file, each `moldcell workcell sim FILE NAME --record
// DIR/NAME.jsonl` logging to DIR/NAME.log, run apart from the controller so that they outlive a
// killed one; killed if the test ends before stop().
struct WorkcellSims {
  std::map<std::string, pid_t> pids;

  // Starts them and waits for each pty (DIR/NAME.tty); false if one did not come up.
  bool start(const std::filesystem::path& file, const std::filesystem::path& dir,
             const std::vector<std::string>& names) {
    for (const auto& n : names)
      pids[n] = spawn({"workcell", "sim", file.string(), n, "--record", (dir / (n + ".jsonl")).string()},
                      dir / (n + ".log"));
    for (const auto& n : names) {
      for (int i = 0; i < 500 && !std::filesystem::exists(dir / (n + ".tty")); ++i)
        std::this_thread::sleep_for(std::chrono::milliseconds(20));
      if (!std::filesystem::exists(dir / (n + ".tty"))) return false;
    }
    return true;
  }
  // SIGTERM to each (they write their records then); true if every one exited 0.
  bool stop() {
    bool clean = true;
    for (auto& [n, pid] : pids) {
      kill(pid, SIGTERM);
      if (wait_exit(pid, 30) != 0) clean = false;
    }
    pids.clear();
    return clean;
  }
  ~WorkcellSims() {
    for (auto& [n, pid] : pids) {
      kill(pid, SIGKILL);
      waitpid(pid, nullptr, 0);
    }
  }
};

}  // namespace moldcell::e2e
