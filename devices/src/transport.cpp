// Transports: libserialport for serial devices, termios for ptys libserialport refuses, TCP for
// networked serial bridges. All I/O is non-blocking on one descriptor, waited for with poll().

#include <moldcell/devices/transport.hpp>

#include <algorithm>
#include <cerrno>
#include <chrono>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <iterator>
#include <sstream>
#include <thread>

#include <fcntl.h>
#include <netdb.h>
#include <netinet/in.h>
#include <netinet/tcp.h>
#include <poll.h>
#include <sys/file.h>
#include <sys/ioctl.h>
#include <sys/socket.h>
#include <sys/stat.h>
#include <sys/sysmacros.h>
#include <termios.h>
#include <unistd.h>

#include <fmt/format.h>
#include <libserialport.h>

#include <moldcell/core/log.hpp>

#include "fd_transport.hpp"

namespace moldcell::devices {

void describe(TransportParams& p, core::FieldVisitor& v) {
  v.field("port", p.port);
  v.field("baud", p.baud, {0, 4000000});
  v.field("dtr", p.dtr);
  v.field("rts", p.rts);
  v.field("reset_delay_s", p.reset_delay_s, {0, 30});
  v.field("connect_timeout_s", p.connect_timeout_s, {0.1, 120});
}

namespace detail {
namespace {

using Clock = std::chrono::steady_clock;

int to_poll_ms(double seconds) {
  if (seconds <= 0) return 0;
  return static_cast<int>(std::min(seconds * 1000.0 + 0.999, 2.0e9));
}

double seconds_since(Clock::time_point t0) {
  return std::chrono::duration<double>(Clock::now() - t0).count();
}

}  // namespace

core::Error device_error(const std::string& port, const std::string& what, int err) {
  return core::Error{core::ErrorCode::Device,
                     port + ": " + what + (err ? ": " + std::string(std::strerror(err)) : "")};
}

namespace {

std::string held_message(const std::string& port, const PortHolder& h) {
  return fmt::format(
      "{}: the port is held by another process (pid {}{}{}); one controller per port — stop it "
      "first",
      port, h.pid, h.command.empty() ? "" : ": ", h.command);
}

}  // namespace

core::Result<void> refuse_if_held(const std::string& port) {
  if (auto h = port_holder(port); h && h->pid != ::getpid())
    return core::fail(core::ErrorCode::Device, held_message(port, *h));
  return {};
}

core::Result<void> lock_port(int fd, const std::string& port) {
  ::ioctl(fd, TIOCEXCL);
  if (::flock(fd, LOCK_EX | LOCK_NB) == 0) return {};
  const int err = errno;
  if (err != EWOULDBLOCK) return tl::unexpected(device_error(port, "cannot lock the port", err));
  if (auto h = port_holder(port)) return core::fail(core::ErrorCode::Device, held_message(port, *h));
  return core::fail(core::ErrorCode::Device,
                    port + ": the port is held by another process; one controller per port");
}

void wait_reset_delay(const TransportParams& params) {
  if (params.reset_delay_s > 0)
    std::this_thread::sleep_for(std::chrono::duration<double>(params.reset_delay_s));
}

core::Result<std::size_t> FdTransport::read(char* buffer, std::size_t capacity, double timeout_s) {
  if (fd_ < 0) return tl::unexpected(device_error(params_.port, "read on a closed link", 0));
  pollfd p{fd_, POLLIN, 0};
  int n = ::poll(&p, 1, to_poll_ms(timeout_s));
  if (n < 0) {
    if (errno == EINTR) return std::size_t{0};
    return tl::unexpected(device_error(params_.port, "poll failed", errno));
  }
  if (n == 0) return std::size_t{0};
  if (p.revents & POLLNVAL) return tl::unexpected(device_error(params_.port, "link closed", 0));
  ssize_t got = ::read(fd_, buffer, capacity);
  if (got > 0) return static_cast<std::size_t>(got);
  if (got < 0 && (errno == EAGAIN || errno == EINTR)) {
    if (p.revents & (POLLHUP | POLLERR)) return tl::unexpected(device_error(params_.port, "link hung up", 0));
    return std::size_t{0};
  }
  // EOF after poll said readable, EIO (the pty master or the USB device went away), HUP.
  return tl::unexpected(device_error(params_.port, "link lost", got < 0 ? errno : 0));
}

core::Result<void> FdTransport::write(const char* data, std::size_t size, double timeout_s) {
  if (fd_ < 0) return tl::unexpected(device_error(params_.port, "write on a closed link", 0));
  const auto t0 = Clock::now();
  int zero_passes = 0;
  bool reapplied = false;
  std::size_t done = 0;
  while (done < size) {
    ssize_t n = ::write(fd_, data + done, size - done);
    if (n > 0) {
      done += static_cast<std::size_t>(n);
      zero_passes = 0;
      continue;
    }
    const int err = n < 0 ? errno : 0;
    if (n < 0 && err != EAGAIN && err != EINTR) {
      if (err == EIO || err == EPIPE || err == ENXIO || err == ENODEV || err == ECONNRESET || reapplied)
        return tl::unexpected(device_error(params_.port, "write failed", err));
      // A settings hiccup (EINVAL after a driver reset): re-apply every setting once and retry.
      reapplied = true;
      if (auto r = apply_settings(); !r) return r;
      continue;
    }
    if (++zero_passes > 5)
      return tl::unexpected(
          device_error(params_.port, "writes put no bytes on the wire 5 times in a row", 0));
    const double left = timeout_s - seconds_since(t0);
    if (left <= 0)
      return tl::unexpected(core::Error{core::ErrorCode::Timeout, params_.port + ": write timed out"});
    // Back off: wait for room, at most 1, 2, 4, ... ms per pass.
    pollfd p{fd_, POLLOUT, 0};
    int pr = ::poll(&p, 1, std::min(to_poll_ms(left), 1 << (zero_passes - 1)));
    if (pr > 0 && (p.revents & (POLLERR | POLLHUP | POLLNVAL)))
      return tl::unexpected(device_error(params_.port, "link lost while writing", 0));
  }
  return {};
}

core::Result<void> FdTransport::reopen() {
  close();
  return open_port();
}

namespace {

/// A serial device through libserialport.
class SerialTransport final : public FdTransport {
 public:
  SerialTransport(TransportParams params, std::string device)
      : FdTransport(std::move(params)), device_(std::move(device)) {}
  ~SerialTransport() override { close(); }

  const char* kind() const override { return "serial"; }

  void close() override {
    if (port_) {
      sp_close(port_);
      sp_free_port(port_);
      port_ = nullptr;
    }
    fd_ = -1;
  }

  core::Result<void> open_port() override {
    if (auto r = refuse_if_held(params_.port); !r) return r;
    if (sp_get_port_by_name(device_.c_str(), &port_) != SP_OK) {
      port_ = nullptr;
      return tl::unexpected(device_error(params_.port, "libserialport does not know the device", 0));
    }
    if (sp_open(port_, SP_MODE_READ_WRITE) != SP_OK) {
      const int err = sp_last_error_code();
      sp_free_port(port_);
      port_ = nullptr;
      return tl::unexpected(
          device_error(params_.port, err == EBUSY ? "the port is in exclusive use" : "cannot open", err));
    }
    int fd = -1;
    if (sp_get_port_handle(port_, &fd) != SP_OK || fd < 0) {
      close();
      return tl::unexpected(device_error(params_.port, "no descriptor for the port", 0));
    }
    if (auto r = lock_port(fd, params_.port); !r) {
      close();
      return r;
    }
    if (auto r = apply_settings(); !r) {
      close();
      return r;
    }
    fd_ = fd;
    ::fcntl(fd_, F_SETFD, FD_CLOEXEC);
    ::fcntl(fd_, F_SETFL, ::fcntl(fd_, F_GETFL) | O_NONBLOCK);
    wait_reset_delay(params_);
    return {};
  }

  core::Result<void> apply_settings() override {
    sp_port_config* config = nullptr;
    if (sp_new_config(&config) != SP_OK)
      return tl::unexpected(device_error(params_.port, "out of memory", 0));
    bool ok =
        sp_set_config_baudrate(config, params_.baud) == SP_OK && sp_set_config_bits(config, 8) == SP_OK &&
        sp_set_config_parity(config, SP_PARITY_NONE) == SP_OK && sp_set_config_stopbits(config, 1) == SP_OK &&
        sp_set_config_flowcontrol(config, SP_FLOWCONTROL_NONE) == SP_OK &&
        sp_set_config_xon_xoff(config, SP_XONXOFF_DISABLED) == SP_OK &&
        sp_set_config_cts(config, SP_CTS_IGNORE) == SP_OK &&
        sp_set_config_dsr(config, SP_DSR_IGNORE) == SP_OK &&
        sp_set_config_dtr(config, params_.dtr ? SP_DTR_ON : SP_DTR_OFF) == SP_OK &&
        sp_set_config_rts(config, params_.rts ? SP_RTS_ON : SP_RTS_OFF) == SP_OK;
    ok = ok && sp_set_config(port_, config) == SP_OK;
    sp_free_config(config);
    if (!ok) {
      char* msg = sp_last_error_message();
      std::string text = msg ? msg : "unknown error";
      if (msg) sp_free_error_message(msg);
      return tl::unexpected(core::Error{core::ErrorCode::Device, params_.port + ": cannot apply " +
                                                                     std::to_string(params_.baud) +
                                                                     " 8N1 without flow control: " + text});
    }
    return {};
  }

 private:
  std::string device_;
  sp_port* port_ = nullptr;
};

speed_t standard_speed(int baud) {
  switch (baud) {
    case 9600:
      return B9600;
    case 19200:
      return B19200;
    case 38400:
      return B38400;
    case 57600:
      return B57600;
    case 115200:
      return B115200;
    case 230400:
      return B230400;
    case 460800:
      return B460800;
    case 500000:
      return B500000;
    case 576000:
      return B576000;
    case 921600:
      return B921600;
    case 1000000:
      return B1000000;
    default:
      return 0;
  }
}

/// A tty libserialport refuses (pseudo-terminals: it looks ports up in sysfs), through termios.
class TermiosTransport final : public FdTransport {
 public:
  explicit TermiosTransport(TransportParams params) : FdTransport(std::move(params)) {}
  ~TermiosTransport() override { close(); }

  const char* kind() const override { return "termios"; }

  void close() override {
    if (fd_ >= 0) ::close(fd_);
    fd_ = -1;
  }

  core::Result<void> open_port() override {
    if (auto r = refuse_if_held(params_.port); !r) return r;
    int fd = ::open(params_.port.c_str(), O_RDWR | O_NOCTTY | O_NONBLOCK | O_CLOEXEC);
    if (fd < 0) {
      const int err = errno;
      if (err == ENOENT) return core::fail(core::ErrorCode::Device, params_.port + ": no such port");
      if (err == EBUSY) {
        if (auto h = port_holder(params_.port))
          return core::fail(core::ErrorCode::Device, held_message(params_.port, *h));
        return tl::unexpected(
            device_error(params_.port, "the port is in exclusive use by another process", err));
      }
      return tl::unexpected(device_error(params_.port, "cannot open", err));
    }
    if (!::isatty(fd)) {
      ::close(fd);
      return core::fail(core::ErrorCode::InvalidArgument, params_.port + " is not a serial port (not a tty)");
    }
    if (auto r = lock_port(fd, params_.port); !r) {
      ::close(fd);
      return r;
    }
    fd_ = fd;
    if (auto r = apply_settings(); !r) {
      close();
      return r;
    }
    wait_reset_delay(params_);
    return {};
  }

  core::Result<void> apply_settings() override {
    termios tio{};
    if (::tcgetattr(fd_, &tio) != 0) return tl::unexpected(device_error(params_.port, "tcgetattr", errno));
    ::cfmakeraw(&tio);
    tio.c_cflag &= ~(CSIZE | PARENB | CSTOPB | CRTSCTS);
    tio.c_cflag |= CS8 | CLOCAL | CREAD;
    tio.c_iflag &= ~(IXON | IXOFF | IXANY);
    tio.c_cc[VMIN] = 0;
    tio.c_cc[VTIME] = 0;
    const speed_t speed = standard_speed(params_.baud);
    if (speed) {
      ::cfsetispeed(&tio, speed);
      ::cfsetospeed(&tio, speed);
    }
    if (::tcsetattr(fd_, TCSANOW, &tio) != 0)
      return tl::unexpected(device_error(params_.port, "tcsetattr", errno));
    if (!speed) {
      if (int err = set_custom_baud(fd_, params_.baud); err != 0)
        return tl::unexpected(
            device_error(params_.port, "cannot set " + std::to_string(params_.baud) + " baud", err));
    }
    // Modem lines: a pty has none (the ioctl fails with EINVAL/ENOTTY), a real tty gets them.
    int dtr = TIOCM_DTR, rts = TIOCM_RTS;
    ::ioctl(fd_, params_.dtr ? TIOCMBIS : TIOCMBIC, &dtr);
    ::ioctl(fd_, params_.rts ? TIOCMBIS : TIOCMBIC, &rts);
    return {};
  }
};

/// A networked serial bridge (ser2net, ESP3D, ...): raw bytes over TCP.
class TcpTransport final : public FdTransport {
 public:
  TcpTransport(TransportParams params, std::string host, std::string service)
      : FdTransport(std::move(params)), host_(std::move(host)), service_(std::move(service)) {}
  ~TcpTransport() override { close(); }

  const char* kind() const override { return "tcp"; }

  void close() override {
    if (fd_ >= 0) ::close(fd_);
    fd_ = -1;
  }

  core::Result<void> open_port() override {
    addrinfo hints{};
    hints.ai_family = AF_UNSPEC;
    hints.ai_socktype = SOCK_STREAM;
    addrinfo* list = nullptr;
    if (int rc = ::getaddrinfo(host_.c_str(), service_.c_str(), &hints, &list); rc != 0)
      return core::fail(core::ErrorCode::Device, params_.port + ": cannot resolve: " + ::gai_strerror(rc));
    int last_err = 0;
    for (addrinfo* a = list; a; a = a->ai_next) {
      int fd = ::socket(a->ai_family, a->ai_socktype | SOCK_NONBLOCK | SOCK_CLOEXEC, a->ai_protocol);
      if (fd < 0) {
        last_err = errno;
        continue;
      }
      int rc = ::connect(fd, a->ai_addr, a->ai_addrlen);
      if (rc != 0 && errno == EINPROGRESS) {
        pollfd p{fd, POLLOUT, 0};
        rc = ::poll(&p, 1, to_poll_ms(params_.connect_timeout_s)) == 1 ? 0 : -1;
        int soerr = rc == 0 ? 0 : ETIMEDOUT;
        socklen_t len = sizeof soerr;
        if (rc == 0) ::getsockopt(fd, SOL_SOCKET, SO_ERROR, &soerr, &len);
        if (soerr != 0) {
          errno = soerr;
          rc = -1;
        }
      }
      if (rc == 0) {
        int one = 1;
        ::setsockopt(fd, IPPROTO_TCP, TCP_NODELAY, &one, sizeof one);
        fd_ = fd;
        ::freeaddrinfo(list);
        wait_reset_delay(params_);
        return {};
      }
      last_err = errno;
      ::close(fd);
    }
    ::freeaddrinfo(list);
    return tl::unexpected(device_error(params_.port, "cannot connect", last_err));
  }

  core::Result<void> apply_settings() override { return {}; }

 private:
  std::string host_;
  std::string service_;
};

}  // namespace
}  // namespace detail

std::optional<PortHolder> port_holder(const std::string& port) {
  if (port.rfind("tcp://", 0) == 0) return std::nullopt;
  struct stat st {};
  if (::stat(port.c_str(), &st) != 0) return std::nullopt;
  // /proc/locks: "1: FLOCK  ADVISORY  WRITE 1234 00:05:87 0 EOF" (maj:min of the file system, inode).
  std::ifstream locks("/proc/locks");
  const std::string want = fmt::format("{:02x}:{:02x}:{}", major(st.st_dev), minor(st.st_dev), st.st_ino);
  std::string line;
  while (std::getline(locks, line)) {
    std::istringstream in(line);
    std::string id, kind, mode, access, pid, where;
    in >> id >> kind;
    if (kind == "->") in >> kind;  // a waiter
    in >> mode >> access >> pid >> where;
    if (kind != "FLOCK" || where != want) continue;
    PortHolder h;
    h.pid = std::atoi(pid.c_str());
    std::ifstream cmdline("/proc/" + pid + "/cmdline", std::ios::binary);
    std::string text((std::istreambuf_iterator<char>(cmdline)), std::istreambuf_iterator<char>());
    for (char& c : text)
      if (c == '\0') c = ' ';
    while (!text.empty() && text.back() == ' ') text.pop_back();
    h.command = text;
    return h;
  }
  return std::nullopt;
}

core::Result<std::unique_ptr<Transport>> open_transport(const TransportParams& params) {
  using namespace detail;
  if (params.port.empty()) return core::fail(core::ErrorCode::InvalidArgument, "no port given");
  if (params.port.rfind("tcp://", 0) == 0) {
    const std::string rest = params.port.substr(6);
    const auto colon = rest.rfind(':');
    if (colon == std::string::npos || colon == 0 || colon + 1 == rest.size())
      return core::fail(core::ErrorCode::InvalidArgument, params.port + ": expected tcp://host:port");
    std::string host = rest.substr(0, colon);
    if (host.size() > 2 && host.front() == '[' && host.back() == ']') host = host.substr(1, host.size() - 2);
    auto t = std::make_unique<TcpTransport>(params, host, rest.substr(colon + 1));
    if (auto r = t->open_port(); !r) return tl::unexpected(r.error());
    return std::unique_ptr<Transport>(std::move(t));
  }
  if (params.baud <= 0)
    return core::fail(core::ErrorCode::InvalidArgument, params.port + ": baud must be positive");
  std::error_code ec;
  if (!std::filesystem::exists(params.port, ec))
    return core::fail(core::ErrorCode::Device, params.port + ": no such port (is the printer plugged in?)");
  // libserialport finds ports by their sysfs name: give it the real device behind a symlink.
  const std::string device = std::filesystem::canonical(params.port, ec).string();
  auto serial = std::make_unique<SerialTransport>(params, ec ? params.port : device);
  if (auto r = serial->open_port(); r) return std::unique_ptr<Transport>(std::move(serial));
  core::logger("devices")->debug("{}: libserialport refused the port, opening it through termios",
                                 params.port);
  auto tty = std::make_unique<TermiosTransport>(params);
  if (auto r = tty->open_port(); !r) return tl::unexpected(r.error());
  return std::unique_ptr<Transport>(std::move(tty));
}

}  // namespace moldcell::devices
