#include <moldcell/core/atomic_file.hpp>

#include <cerrno>
#include <cstring>
#include <string>

#include <fcntl.h>
#include <sys/stat.h>
#include <unistd.h>

namespace moldcell::core {
namespace {

std::string folder_of(const std::filesystem::path& path) {
  const auto parent = path.parent_path();
  return parent.empty() ? std::string(".") : parent.string();
}

// What a path that is not a regular file or folder is, for messages: "a FIFO (named pipe)".
std::string kind_of(mode_t mode) {
  if (S_ISFIFO(mode)) return "a FIFO (named pipe)";
  if (S_ISCHR(mode)) return "a character device";
  if (S_ISBLK(mode)) return "a block device";
  if (S_ISSOCK(mode)) return "a socket";
  return "a special file";
}

}  // namespace

Result<void> check_input_file(const std::filesystem::path& path) {
  struct stat st {};
  if (::stat(path.c_str(), &st) != 0) return fail(ErrorCode::FileNotFound, path.string() + ": no such file");
  if (S_ISDIR(st.st_mode))
    return fail(ErrorCode::InvalidArgument, path.string() + ": is a folder, not a file");
  if (!S_ISREG(st.st_mode))
    return fail(ErrorCode::InvalidArgument,
                path.string() + ": is " + kind_of(st.st_mode) + ", not a regular file");
  if (::access(path.c_str(), R_OK) != 0)
    return fail(ErrorCode::InvalidArgument, path.string() + ": cannot be read");
  return {};
}

Result<void> check_port(const std::string& port) {
  if (port.rfind("tcp://", 0) == 0) {
    const std::string rest = port.substr(6);
    const auto colon = rest.rfind(':');
    const std::string digits = colon == std::string::npos ? "" : rest.substr(colon + 1);
    const bool numeric =
        !digits.empty() && digits.size() <= 5 && digits.find_first_not_of("0123456789") == std::string::npos;
    if (colon == 0 || !numeric || std::stoi(digits) < 1 || std::stoi(digits) > 65535)
      return fail(ErrorCode::InvalidArgument,
                  port + ": expected tcp://HOST:PORT with PORT a number from 1 to 65535");
    return {};
  }
  struct stat st {};
  if (::stat(port.c_str(), &st) == 0 && (S_ISDIR(st.st_mode) || S_ISREG(st.st_mode)))
    return fail(ErrorCode::InvalidArgument,
                port + (S_ISDIR(st.st_mode) ? ": is a folder" : ": is a regular file") +
                    ", not a serial port (expected a device such as /dev/ttyUSB0, or tcp://HOST:PORT)");
  return {};
}

Result<void> check_output_path(const std::filesystem::path& path) {
  if (path.empty()) return fail(ErrorCode::InvalidArgument, "the output path is empty");
  struct stat st {};
  if (::stat(path.c_str(), &st) == 0) {
    if (S_ISDIR(st.st_mode))
      return fail(ErrorCode::InvalidArgument, path.string() + ": is a folder, not a file");
    if (!S_ISREG(st.st_mode))
      return fail(ErrorCode::InvalidArgument,
                  path.string() + ": is " + kind_of(st.st_mode) + ", not a regular file");
  }
  const std::string folder = folder_of(path);
  struct stat dst {};
  if (::stat(folder.c_str(), &dst) != 0)
    return fail(ErrorCode::InvalidArgument, path.string() + ": the folder " + folder + " does not exist");
  if (!S_ISDIR(dst.st_mode))
    return fail(ErrorCode::InvalidArgument, path.string() + ": " + folder + " is not a folder");
  if (::access(folder.c_str(), W_OK | X_OK) != 0)
    return fail(ErrorCode::InvalidArgument, path.string() + ": the folder " + folder + " is not writable");
  return {};
}

Result<void> check_output_folder(const std::filesystem::path& path) {
  if (path.empty()) return fail(ErrorCode::InvalidArgument, "the output folder is empty");
  struct stat st {};
  if (::stat(path.c_str(), &st) == 0) {
    if (!S_ISDIR(st.st_mode))
      return fail(ErrorCode::InvalidArgument, path.string() + ": exists and is not a folder");
    if (::access(path.c_str(), W_OK | X_OK) != 0)
      return fail(ErrorCode::InvalidArgument, path.string() + ": the folder is not writable");
    return {};
  }
  // Missing: it will be created, so the nearest ancestor that exists must be a writable folder.
  std::filesystem::path up = path.lexically_normal();
  if (up.filename().empty()) up = up.parent_path();
  do {
    up = up.parent_path();
  } while (!up.empty() && ::stat(up.c_str(), &st) != 0);
  if (up.empty()) {
    up = ".";
    if (::stat(".", &st) != 0) return fail(ErrorCode::InvalidArgument, path.string() + ": cannot be created");
  }
  if (!S_ISDIR(st.st_mode))
    return fail(ErrorCode::InvalidArgument,
                path.string() + ": cannot be created, " + up.string() + " is not a folder");
  if (::access(up.c_str(), W_OK | X_OK) != 0)
    return fail(ErrorCode::InvalidArgument,
                path.string() + ": cannot be created, the folder " + up.string() + " is not writable");
  return {};
}

Result<void> write_file_atomic(const std::filesystem::path& path, std::string_view bytes) {
  const std::string tmp =
      folder_of(path) + "/." + path.filename().string() + ".tmp-" + std::to_string(::getpid());
  const int fd = ::open(tmp.c_str(), O_WRONLY | O_CREAT | O_TRUNC | O_CLOEXEC, 0644);
  if (fd < 0)
    return fail(ErrorCode::Io, path.string() + ": cannot create a file there: " + std::strerror(errno));
  const char* p = bytes.data();
  std::size_t left = bytes.size();
  int err = 0;
  while (left > 0) {
    const ssize_t n = ::write(fd, p, left);
    if (n < 0) {
      if (errno == EINTR) continue;
      err = errno;
      break;
    }
    p += n;
    left -= static_cast<std::size_t>(n);
  }
  if (err == 0 && ::fsync(fd) != 0) err = errno;
  if (::close(fd) != 0 && err == 0) err = errno;
  if (err == 0 && ::rename(tmp.c_str(), path.c_str()) != 0) err = errno;
  if (err != 0) {
    ::unlink(tmp.c_str());
    return fail(ErrorCode::Io, path.string() + ": cannot write the file: " + std::strerror(err));
  }
  // The rename itself is durable once the folder is synced (best effort: some file systems refuse).
  if (const int dir = ::open(folder_of(path).c_str(), O_RDONLY | O_DIRECTORY | O_CLOEXEC); dir >= 0) {
    (void)::fsync(dir);
    ::close(dir);
  }
  return {};
}

}  // namespace moldcell::core
