#pragma once
// A tiny termios serial client for the simulator tests: it opens the pty slave the way a host
// opens a serial port (raw, 8N1), frames lines, reads lines. Deliberately not the devices code.

#include <cstdint>
#include <functional>
#include <optional>
#include <string>
#include <string_view>
#include <vector>

namespace moldcell::sim::test {

/// `N<n> <cmd>*<cs>\n` with the XOR checksum of everything before the `*`.
std::string frame(std::int64_t n, std::string_view cmd);

class PtyClient {
 public:
  explicit PtyClient(const std::string& path);
  ~PtyClient();
  PtyClient(const PtyClient&) = delete;
  PtyClient& operator=(const PtyClient&) = delete;

  bool is_open() const { return fd_ >= 0; }
  void close();
  void write_raw(std::string_view bytes);
  void send(std::int64_t n, std::string_view cmd) { write_raw(frame(n, cmd)); }
  /// The next line without its terminator (CR and NUL stripped), or nullopt after timeout_s.
  std::optional<std::string> read_line(double timeout_s);
  /// Reads until a line satisfies `pred`; every line read (the match included) is appended to
  /// `seen` when given. nullopt on timeout.
  std::optional<std::string> wait_for(const std::function<bool(const std::string&)>& pred, double timeout_s,
                                      std::vector<std::string>* seen = nullptr);
  /// True once a read returned EOF/EIO (the device went away).
  bool hung_up() const { return hung_up_; }

 private:
  int fd_ = -1;
  std::string buffer_;
  bool hung_up_ = false;
};

bool starts_with(const std::string& s, std::string_view prefix);

}  // namespace moldcell::sim::test
