#include "run_stages.hpp"

#include <fcntl.h>
#include <sys/file.h>
#include <unistd.h>

#include <cerrno>
#include <cstring>
#include <fstream>
#include <string>

#include <fmt/format.h>

#include <moldcell/core/atomic_file.hpp>
#include <moldcell/core/config.hpp>

namespace moldcell::app {

void StageKey::mix(std::string_view bytes) {
  for (const char c : bytes) {
    hash_ ^= static_cast<unsigned char>(c);
    hash_ *= 1099511628211ull;
  }
}

void StageKey::add(std::string_view label, std::string_view bytes) {
  mix(fmt::format("{}:{}:", label, bytes.size()));
  mix(bytes);
}

core::Result<void> StageKey::add_file(std::string_view label, const std::filesystem::path& path) {
  if (auto c = core::check_input_file(path); !c) return c;
  std::ifstream in(path, std::ios::binary);
  if (!in) return core::fail(core::ErrorCode::FileNotFound, path.string() + ": cannot open it");
  std::string bytes((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
  if (in.bad()) return core::fail(core::ErrorCode::Io, path.string() + ": read failed");
  add(label, bytes);
  return {};
}

std::string StageKey::hex() const {
  return fmt::format("{:016x}", hash_);
}

std::optional<nlohmann::json> read_stage_record(const std::filesystem::path& dir) {
  std::error_code ec;
  if (!std::filesystem::is_regular_file(dir / stage_key_file, ec)) return std::nullopt;
  auto j = core::read_json_file(dir / stage_key_file);
  if (!j || !j->is_object() || !j->contains("key") || !(*j)["key"].is_string()) return std::nullopt;
  return *j;
}

bool stage_is_current(const std::filesystem::path& dir, const std::string& key) {
  const auto record = read_stage_record(dir);
  return record && (*record)["key"].get<std::string>() == key;
}

core::Result<void> write_stage_record(const std::filesystem::path& dir, const std::string& key,
                                      nlohmann::json record) {
  record["key"] = key;
  return core::write_json_file(record, dir / stage_key_file);
}

core::Result<void> clear_stage_record(const std::filesystem::path& dir) {
  std::error_code ec;
  std::filesystem::remove(dir / stage_key_file, ec);
  if (ec)
    return core::fail(core::ErrorCode::Io,
                      fmt::format("{}: cannot remove it: {}", (dir / stage_key_file).string(), ec.message()));
  return {};
}

core::Result<FolderLock> FolderLock::acquire(const std::filesystem::path& dir) {
  const auto path = dir / ".moldcell-run.lock";
  const int fd = ::open(path.c_str(), O_RDWR | O_CREAT | O_CLOEXEC, 0644);
  if (fd < 0)
    return core::fail(core::ErrorCode::Io, fmt::format("{}: cannot create the lock file: {}", path.string(),
                                                       std::strerror(errno)));
  if (::flock(fd, LOCK_EX | LOCK_NB) != 0) {
    const int err = errno;
    char buf[32] = {};
    const ssize_t n = ::pread(fd, buf, sizeof buf - 1, 0);
    ::close(fd);
    if (err != EWOULDBLOCK)
      return core::fail(core::ErrorCode::Io,
                        fmt::format("{}: cannot lock it: {}", path.string(), std::strerror(err)));
    std::string holder = n > 0 ? std::string(buf, static_cast<std::size_t>(n)) : std::string();
    while (!holder.empty() && (holder.back() == '\n' || holder.back() == ' ')) holder.pop_back();
    return core::fail(core::ErrorCode::InvalidArgument,
                      fmt::format("{}: another moldcell run{} is using this folder; wait for it to finish "
                                  "or choose another -o",
                                  dir.string(), holder.empty() ? "" : " (pid " + holder + ")"));
  }
  // The holder's pid, for the message a second run prints.
  const std::string pid = std::to_string(::getpid()) + "\n";
  if (::ftruncate(fd, 0) != 0 ||
      ::pwrite(fd, pid.data(), pid.size(), 0) != static_cast<ssize_t>(pid.size())) {
    const int err = errno;
    ::close(fd);
    return core::fail(core::ErrorCode::Io,
                      fmt::format("{}: cannot write it: {}", path.string(), std::strerror(err)));
  }
  return FolderLock(fd);
}

FolderLock::FolderLock(FolderLock&& other) noexcept : fd_(other.fd_) {
  other.fd_ = -1;
}

FolderLock::~FolderLock() {
  if (fd_ >= 0) ::close(fd_);
}

}  // namespace moldcell::app
