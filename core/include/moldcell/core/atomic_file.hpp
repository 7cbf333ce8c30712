#pragma once
// Inputs checked before any work, and writing a file so that it is either complete or absent: the bytes go to
// a temporary file in the target's folder, are flushed to disk, and the temporary is renamed over the target.
// A full disk, an error or a kill part way leaves the previous target untouched (and no stray temporary after
// an error).

#include <filesystem>
#include <string_view>

#include <moldcell/core/error.hpp>

namespace moldcell::core {

/// Checks, before any work, that `path` can be read as an input: it exists and is a regular
/// file (a FIFO would block the reader, a folder or device is no mesh or config).
/// Errors: FileNotFound, InvalidArgument, naming it and what it is.
[[nodiscard]] Result<void> check_input_file(const std::filesystem::path& path);

/// Checks, before any port is opened, that `port` can name a printer's port: tcp://HOST:PORT
/// with PORT a number from 1 to 65535, or a path that is not a folder or regular file (a device,
/// pty or link to one; it need not exist yet). Errors: InvalidArgument, naming it.
[[nodiscard]] Result<void> check_port(const std::string& port);

/// Checks, before any work, that `path` can be written: its folder exists and is writable, and
/// `path` is not itself a folder or another non-regular file. Errors: InvalidArgument, naming it.
[[nodiscard]] Result<void> check_output_path(const std::filesystem::path& path);

/// Checks, before any work, that `path` can hold outputs: it is a writable folder, or it does
/// not exist yet and its nearest existing ancestor is a writable folder (it can be created).
/// Errors: InvalidArgument, naming it and what it is.
[[nodiscard]] Result<void> check_output_folder(const std::filesystem::path& path);

/// Writes `bytes` to `path` through a temporary in the same folder, fsync and rename.
/// Errors: Io, naming the path and the reason (e.g. "No space left on device").
[[nodiscard]] Result<void> write_file_atomic(const std::filesystem::path& path, std::string_view bytes);

}  // namespace moldcell::core
