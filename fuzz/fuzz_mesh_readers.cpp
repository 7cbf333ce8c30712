// libFuzzer entry point: any byte string goes through format detection and every reader.
// The readers must return a Result, never crash, hang, read out of bounds or allocate from
// untrusted counts (the 64 MiB cap keeps gzip bombs and header counts honest).

#include <cstddef>
#include <cstdint>
#include <span>

#include <moldcell/core/mesh_io.hpp>

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  moldcell::core::ReadMeshParams params;
  params.max_bytes = std::size_t{64} << 20;
  auto r = moldcell::core::read_mesh_from_memory(
      std::span<const std::byte>(reinterpret_cast<const std::byte*>(data), size), "fuzz", params);
  if (r) {
    for (const auto& t : r->mesh.triangles)
      for (auto i : t)
        if (i >= r->mesh.vertices.size()) __builtin_trap();
  }
  return 0;
}
