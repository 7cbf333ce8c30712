#pragma once
// Mesh files: read STL (ASCII, binary), OBJ, OFF, PLY (ASCII, binary little/big endian, faces
// and triangle strips), each optionally gzip-compressed (".gz" or gzip magic). Write binary
// STL, OBJ and binary PLY. The format is detected from the content, never from the header
// text alone (binary STL headers often start with "solid").

#include <cstddef>
#include <filesystem>
#include <span>
#include <string>
#include <vector>

#include <moldcell/core/error.hpp>
#include <moldcell/core/mesh.hpp>

namespace moldcell::core {

enum class MeshFormat { StlAscii, StlBinary, Obj, Off, PlyAscii, PlyBinary };
std::string_view to_string(MeshFormat format);

struct ReadMeshParams {
  /// Largest decompressed/in-memory size accepted, bytes. Guards against gzip bombs. Default 4 GiB.
  std::size_t max_bytes = std::size_t{4} << 30;
  /// Drop triangles with a non-finite coordinate (with a warning) instead of rejecting the file.
  bool drop_non_finite = true;
};

struct ReadMeshResult {
  Mesh mesh;
  MeshFormat format = MeshFormat::StlBinary;
  bool gzipped = false;
  std::size_t file_vertices = 0;      ///< vertices as stored in the file (STL: 3 per facet)
  std::vector<std::string> warnings;  ///< defects tolerated while reading, one sentence each
};

/// Reads a mesh file. STL is welded on exact coordinates. Errors: FileNotFound, Io, Parse,
/// InvalidMesh (no usable triangles).
Result<ReadMeshResult> read_mesh(const std::filesystem::path& path, const ReadMeshParams& params = {});
/// Same, from bytes in memory (possibly gzip); `name` is used in messages.
Result<ReadMeshResult> read_mesh_from_memory(std::span<const std::byte> bytes, const std::string& name,
                                             const ReadMeshParams& params = {});

/// Writes by extension: .stl (binary), .obj, .ply (binary little endian). Errors: Io, InvalidArgument.
Result<void> write_mesh(const Mesh& mesh, const std::filesystem::path& path);

/// Reads a whole file into memory, inflating gzip. Errors: FileNotFound, Io, Parse.
Result<std::vector<std::byte>> read_file_bytes(const std::filesystem::path& path, std::size_t max_bytes,
                                               bool* was_gzipped = nullptr);

}  // namespace moldcell::core
