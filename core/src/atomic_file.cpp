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

}  // namespace

Result<void> check_input_file(const std::filesystem::path& path) {
  struct stat st {};
  if (::stat(path.c_str(), &st) != 0) return fail(ErrorCode::FileNotFound, path.string() + ": no such file");
  if (S_ISDIR(st.st_mode))
    return fail(ErrorCode::InvalidArgument, path.string() + ": is a folder, not a file");
  if (!S_ISREG(st.st_mode))
    return fail(ErrorCode::InvalidArgument,
                path.string() + ": is not a regular file (a device, FIFO or socket)");
  if (::access(path.c_str(), R_OK) != 0)
    return fail(ErrorCode::InvalidArgument, path.string() + ": cannot be read");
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
                  path.string() + ": is not a regular file (a device, FIFO or socket)");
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
  return {};
}

}  // namespace moldcell::core
