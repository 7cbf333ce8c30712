#include "pty_client.hpp"

#include <fcntl.h>
#include <poll.h>
#include <termios.h>
#include <unistd.h>

#include <cerrno>
#include <chrono>

#include <fmt/format.h>

namespace moldcell::sim::test {

std::string frame(std::int64_t n, std::string_view cmd) {
  const std::string line = fmt::format("N{} {}", n, cmd);
  int cs = 0;
  for (unsigned char c : line) cs ^= c;
  return fmt::format("{}*{}\n", line, cs);
}

bool starts_with(const std::string& s, std::string_view prefix) {
  return s.compare(0, prefix.size(), prefix) == 0;
}

PtyClient::PtyClient(const std::string& path) {
  fd_ = ::open(path.c_str(), O_RDWR | O_NOCTTY | O_NONBLOCK | O_CLOEXEC);
  if (fd_ < 0) return;
  termios t{};
  if (::tcgetattr(fd_, &t) == 0) {
    ::cfmakeraw(&t);
    ::cfsetspeed(&t, B115200);
    t.c_cflag |= CLOCAL | CREAD;
    ::tcsetattr(fd_, TCSANOW, &t);
  }
}

PtyClient::~PtyClient() {
  close();
}

void PtyClient::close() {
  if (fd_ >= 0) ::close(fd_);
  fd_ = -1;
}

void PtyClient::write_raw(std::string_view bytes) {
  while (!bytes.empty() && fd_ >= 0) {
    const ssize_t w = ::write(fd_, bytes.data(), bytes.size());
    if (w > 0) {
      bytes.remove_prefix(static_cast<std::size_t>(w));
    } else if (w < 0 && errno == EAGAIN) {
      pollfd p{fd_, POLLOUT, 0};
      ::poll(&p, 1, 100);
    } else {
      hung_up_ = true;
      return;
    }
  }
}

std::optional<std::string> PtyClient::read_line(double timeout_s) {
  using clock = std::chrono::steady_clock;
  const auto deadline = clock::now() + std::chrono::duration<double>(timeout_s);
  for (;;) {
    const std::size_t nl = buffer_.find('\n');
    if (nl != std::string::npos) {
      std::string line = buffer_.substr(0, nl);
      buffer_.erase(0, nl + 1);
      std::string clean;
      for (char c : line)
        if (c != '\r' && c != '\0') clean += c;
      return clean;
    }
    if (fd_ < 0) return std::nullopt;
    const auto left = std::chrono::duration<double>(deadline - clock::now()).count();
    if (left <= 0) return std::nullopt;
    pollfd p{fd_, POLLIN, 0};
    if (::poll(&p, 1, static_cast<int>(left * 1000) + 1) <= 0) continue;
    char buf[4096];
    const ssize_t r = ::read(fd_, buf, sizeof buf);
    if (r > 0) {
      buffer_.append(buf, static_cast<std::size_t>(r));
    } else if (r == 0 || (errno != EAGAIN && errno != EINTR)) {
      hung_up_ = true;
      return std::nullopt;
    }
  }
}

std::optional<std::string> PtyClient::wait_for(const std::function<bool(const std::string&)>& pred,
                                               double timeout_s, std::vector<std::string>* seen) {
  using clock = std::chrono::steady_clock;
  const auto deadline = clock::now() + std::chrono::duration<double>(timeout_s);
  for (;;) {
    const auto left = std::chrono::duration<double>(deadline - clock::now()).count();
    if (left <= 0) return std::nullopt;
    auto line = read_line(left);
    if (!line) return std::nullopt;
    if (seen) seen->push_back(*line);
    if (pred(*line)) return line;
  }
}

}  // namespace moldcell::sim::test
