#pragma once
// What lets `moldcell run` reuse finished stages and keep two runs out of one folder: a stage key
// (a digest of the stage's input files and its resolved config) stored in the stage's output
// folder, and an exclusive lock on the results folder.

#include <cstdint>
#include <filesystem>
#include <optional>
#include <string>
#include <string_view>

#include <nlohmann/json.hpp>

#include <moldcell/core/error.hpp>

namespace moldcell::app {

/// A digest of a stage's inputs: FNV-1a 64 over labelled byte strings, in the order added (each
/// label and length is hashed too, so no two different sequences of inputs collide by
/// concatenation). Not cryptographic: it tells changed inputs from unchanged ones.
class StageKey {
 public:
  /// Adds `bytes` under `label` (a config as resolved JSON text, a flag, another stage's key).
  void add(std::string_view label, std::string_view bytes);
  /// Adds a file's bytes under `label`. Errors: FileNotFound, Io.
  [[nodiscard]] core::Result<void> add_file(std::string_view label, const std::filesystem::path& path);
  /// The digest as 16 hex digits.
  std::string hex() const;

 private:
  void mix(std::string_view bytes);
  std::uint64_t hash_ = 1469598103934665603ull;
};

/// The file in a stage's folder that holds its key; written last, when the stage is complete.
inline constexpr const char* stage_key_file = "stage_key.json";

/// The stage_key.json of `dir` when it exists and parses, else nullopt.
std::optional<nlohmann::json> read_stage_record(const std::filesystem::path& dir);
/// True when `dir` holds a complete stage computed from `key`.
bool stage_is_current(const std::filesystem::path& dir, const std::string& key);
/// Writes `record` (with "key" set to `key`) as `dir`/stage_key.json, atomically. Errors: Io.
[[nodiscard]] core::Result<void> write_stage_record(const std::filesystem::path& dir, const std::string& key,
                                                    nlohmann::json record);
/// Removes `dir`/stage_key.json before a stage is recomputed, so that a run killed part way
/// never leaves a key beside a half-written stage. Errors: Io.
[[nodiscard]] core::Result<void> clear_stage_record(const std::filesystem::path& dir);

/// An exclusive advisory lock (flock) on `dir`/.moldcell-run.lock, held while the object lives and
/// released by the kernel if the process dies: a second `moldcell run` on the same folder is
/// refused instead of interleaving its writes with the first one's.
class FolderLock {
 public:
  /// Takes the lock without waiting. Errors: InvalidArgument naming the folder and the holder's pid when
  /// another process holds it; Io when the lock file cannot be created.
  static core::Result<FolderLock> acquire(const std::filesystem::path& dir);
  FolderLock(FolderLock&& other) noexcept;
  FolderLock& operator=(FolderLock&&) = delete;
  FolderLock(const FolderLock&) = delete;
  ~FolderLock();

 private:
  explicit FolderLock(int fd) : fd_(fd) {}
  int fd_ = -1;
};

}  // namespace moldcell::app
