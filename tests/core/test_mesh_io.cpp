// Mesh readers and writers: formats, detection by content, round trips, hostile headers.

#include <catch2/catch.hpp>
#include <cstring>
#include <fstream>

#include <sys/resource.h>
#include <sys/wait.h>
#include <unistd.h>
#include <zlib.h>

#include <moldcell/core/mesh_io.hpp>
#include <moldcell/core/validate.hpp>

#include "test_util.hpp"

using namespace moldcell;

namespace {

std::vector<std::byte> bytes_of(const std::string& s) {
  std::vector<std::byte> b(s.size());
  std::memcpy(b.data(), s.data(), s.size());
  return b;
}

core::Result<core::ReadMeshResult> read_text(const std::string& s) {
  return core::read_mesh_from_memory(bytes_of(s), "test");
}

std::filesystem::path temp_path(const std::string& name) {
  return std::filesystem::temp_directory_path() /
         ("moldcell_test_" + std::to_string(::getpid()) + "_" + name);
}

}  // namespace

TEST_CASE("ASCII STL with two solids and a quad loop", "[io]") {
  auto r = read_text(
      "solid a\n facet normal 0 0 1\n  outer loop\n   vertex 0 0 0\n   vertex 1 0 0\n   vertex 1 1 0\n"
      "   vertex 0 1 0\n  endloop\n endfacet\nendsolid a\nsolid b\nfacet normal 0 0 0\nouter loop\n"
      "vertex 0 0 1\nvertex 1 0 1\nvertex 1 1 1\nendloop\nendfacet\nendsolid b\n");
  REQUIRE(r);
  CHECK(r->format == core::MeshFormat::StlAscii);
  CHECK(r->mesh.triangles.size() == 3);
  CHECK(r->mesh.vertices.size() == 7);  // welded: the quad's 4 corners, then 3 more
}

TEST_CASE("ASCII STL syntax errors name the line", "[io]") {
  auto r = read_text("solid a\nfacet normal 0 0 1\nouter loop\nvertex 0 0 zero\n");
  REQUIRE_FALSE(r);
  CHECK(r.error().code == core::ErrorCode::Parse);
  CHECK_THAT(r.error().message, Catch::Contains("line 4") && Catch::Contains("zero"));
}

TEST_CASE("OBJ: polygons are fan-triangulated, negative and slashed indices resolve", "[io]") {
  auto r = read_text(
      "# quad and a relative triangle\nv 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nvt 0 0\nvn 0 0 1\n"
      "f 1/1/1 2/1/1 3/1/1 4/1/1\nv 0 0 1\nf -1 -5 -4\n");
  REQUIRE(r);
  CHECK(r->format == core::MeshFormat::Obj);
  REQUIRE(r->mesh.triangles.size() == 3);
  CHECK(r->mesh.triangles[0] == core::Triangle{0, 1, 2});
  CHECK(r->mesh.triangles[1] == core::Triangle{0, 2, 3});
  CHECK(r->mesh.triangles[2] == core::Triangle{4, 0, 1});
}

TEST_CASE("OBJ index out of range is a parse error, not an out-of-bounds read", "[io]") {
  auto r = core::read_mesh(test::model("bad/obj_index_out_of_range.obj"));
  REQUIRE_FALSE(r);
  CHECK(r.error().code == core::ErrorCode::Parse);
  CHECK_THAT(r.error().message, Catch::Contains("vertex 99"));
}

TEST_CASE("OFF with comments and colours", "[io]") {
  auto r = read_text(
      "OFF\n# a tetrahedron\n4 4 6\n0 0 0\n1 0 0\n0 1 0\n0 0 1\n3 0 2 1 255 0 0\n3 0 1 3\n3 1 2 3\n3 0 3 "
      "2\n");
  REQUIRE(r);
  CHECK(r->format == core::MeshFormat::Off);
  CHECK(r->mesh.triangles.size() == 4);
  auto v = core::validate(r->mesh);
  REQUIRE(v);
  CHECK(v->closed);
  CHECK(v->outward);
}

TEST_CASE("OFF with impossible counts is refused before allocating", "[io]") {
  auto r = read_text("OFF\n2000000000 2000000000 0\n0 0 0\n");
  REQUIRE_FALSE(r);
  CHECK(r.error().code == core::ErrorCode::Parse);
}

TEST_CASE("PLY ASCII, binary little and big endian read the same mesh", "[io]") {
  const std::string header_tail =
      "element vertex 4\nproperty float x\nproperty float y\nproperty float z\nproperty uchar red\n"
      "element face 4\nproperty list uchar int vertex_indices\nend_header\n";
  auto ascii = read_text("ply\nformat ascii 1.0\ncomment test\n" + header_tail +
                         "0 0 0 1\n1 0 0 2\n0 1 0 3\n0 0 1 4\n3 0 2 1\n3 0 1 3\n3 1 2 3\n3 0 3 2\n");
  REQUIRE(ascii);
  CHECK(ascii->format == core::MeshFormat::PlyAscii);
  for (bool big : {false, true}) {
    std::string body;
    auto put = [&](const void* p, std::size_t n) {
      std::string raw(static_cast<const char*>(p), n);
      if (big) std::reverse(raw.begin(), raw.end());
      body += raw;
    };
    const float pts[4][3] = {{0, 0, 0}, {1, 0, 0}, {0, 1, 0}, {0, 0, 1}};
    for (auto& p : pts) {
      for (float c : p) put(&c, 4);
      const unsigned char red = 7;
      body.push_back(static_cast<char>(red));
    }
    const int faces[4][3] = {{0, 2, 1}, {0, 1, 3}, {1, 2, 3}, {0, 3, 2}};
    for (auto& f : faces) {
      body.push_back(3);
      for (int i : f) put(&i, 4);
    }
    auto bin = read_text(std::string("ply\nformat ") + (big ? "binary_big_endian" : "binary_little_endian") +
                         " 1.0\n" + header_tail + body);
    REQUIRE(bin);
    CHECK(bin->format == core::MeshFormat::PlyBinary);
    CHECK(bin->mesh.triangles == ascii->mesh.triangles);
    CHECK(bin->mesh.vertices == ascii->mesh.vertices);
  }
}

TEST_CASE("PLY triangle strips alternate winding and restart at -1", "[io]") {
  auto r = read_text(
      "ply\nformat ascii 1.0\nelement vertex 5\nproperty float x\nproperty float y\nproperty float z\n"
      "element tristrips 1\nproperty list int int vertex_indices\nend_header\n"
      "0 0 0\n1 0 0\n0 1 0\n1 1 0\n2 1 0\n6 0 1 2 3 -1 2\n");
  REQUIRE(r);
  REQUIRE(r->mesh.triangles.size() == 2);
  CHECK(r->mesh.triangles[0] == core::Triangle{0, 1, 2});
  CHECK(r->mesh.triangles[1] == core::Triangle{2, 1, 3});  // second strip triangle flipped back to CCW
}

TEST_CASE("binary STL whose header starts with 'solid' is read as binary", "[io]") {
  auto r = core::read_mesh(test::model("bad/binary_header_starts_with_solid.stl"));
  REQUIRE(r);
  CHECK(r->format == core::MeshFormat::StlBinary);
  CHECK(r->mesh.triangles.size() == 528);
  auto v = core::validate(r->mesh);
  REQUIRE(v);
  CHECK(v->verdict == core::Verdict::Ready);
}

TEST_CASE("binary STL header counts are checked against the file size", "[io]") {
  SECTION("4 billion triangles declared, 12 present: reads 12 without allocating for the header") {
    auto r = core::read_mesh(test::model("bad/header_count_4billion.stl"));
    REQUIRE(r);
    CHECK(r->mesh.triangles.size() == 12);
    REQUIRE(r->warnings.size() == 1);
    CHECK_THAT(r->warnings[0], Catch::Contains("4294967295"));
  }
#if !defined(__SANITIZE_ADDRESS__)  // ASan reserves terabytes of shadow memory up front
  SECTION("4 billion triangles declared: the read fits in 256 MB more address space") {
    // In a child whose address space may grow by 256 MB only: an allocation sized by the header
    // (4294967295 records) would fail and the child would not exit 0.
    const auto file = test::model("bad/header_count_4billion.stl");
    const pid_t child = ::fork();
    REQUIRE(child >= 0);
    if (child == 0) {
      unsigned long pages = 0;
      std::ifstream("/proc/self/statm") >> pages;
      const rlim_t limit = pages * static_cast<rlim_t>(::sysconf(_SC_PAGESIZE)) + (rlim_t{256} << 20);
      const rlimit cap{limit, limit};
      ::setrlimit(RLIMIT_AS, &cap);
      try {
        auto r = core::read_mesh(file);
        ::_exit(r && r->mesh.triangles.size() == 12 ? 0 : 1);
      } catch (...) {
        ::_exit(2);
      }
    }
    int status = 0;
    REQUIRE(::waitpid(child, &status, 0) == child);
    CHECK(WIFEXITED(status));
    CHECK(WEXITSTATUS(status) == 0);
  }
#endif
  SECTION("too large: reads what is there") {
    auto r = core::read_mesh(test::model("bad/header_count_too_large.stl"));
    REQUIRE(r);
    CHECK(r->mesh.triangles.size() == 528);
    CHECK(r->warnings.size() == 1);
  }
  SECTION("too small: reads the declared records, not misdetected as ASCII") {
    auto r = core::read_mesh(test::model("bad/header_count_too_small.stl"));
    REQUIRE(r);
    CHECK(r->format == core::MeshFormat::StlBinary);
    CHECK(r->mesh.triangles.size() == 428);
    CHECK(r->warnings.size() == 1);
  }
  SECTION("truncated inside a record: refused, never read past the end") {
    auto r = core::read_mesh(test::model("bad/truncated_binary.stl"));
    REQUIRE_FALSE(r);
    CHECK(r.error().code == core::ErrorCode::Parse);
    CHECK_THAT(r.error().message, Catch::Contains("truncated"));
  }
}

TEST_CASE("non-finite coordinates drop their facets with a warning", "[io]") {
  for (const char* f : {"bad/ascii_nan.stl", "bad/binary_nan_inf.stl"}) {
    INFO(f);
    auto r = core::read_mesh(test::model(f));
    REQUIRE(r);
    CHECK(r->mesh.triangles.size() < 12);
    REQUIRE_FALSE(r->warnings.empty());
    CHECK_THAT(r->warnings[0], Catch::Contains("non-finite"));
    for (const auto& v : r->mesh.vertices) CHECK(core::is_finite(v));
  }
}

TEST_CASE("empty and missing files", "[io]") {
  auto empty = core::read_mesh(test::model("bad/empty.stl"));
  REQUIRE_FALSE(empty);
  CHECK(empty.error().code == core::ErrorCode::Parse);
  CHECK_THAT(empty.error().message, Catch::Contains("empty file"));
  auto missing = core::read_mesh("/nonexistent/model.stl");
  REQUIRE_FALSE(missing);
  CHECK(missing.error().code == core::ErrorCode::FileNotFound);
}

TEST_CASE("write and read back STL, OBJ and PLY", "[io]") {
  auto src = core::read_mesh(test::model("real/stl/eight.stl"));
  REQUIRE(src);
  for (const char* ext : {".stl", ".obj", ".ply"}) {
    INFO(ext);
    const auto path = temp_path(std::string("roundtrip") + ext);
    REQUIRE(core::write_mesh(src->mesh, path));
    auto back = core::read_mesh(path);
    std::filesystem::remove(path);
    REQUIRE(back);
    CHECK(back->mesh.triangles.size() == src->mesh.triangles.size());
    CHECK(back->mesh.vertices.size() == src->mesh.vertices.size());
    CHECK(core::signed_volume(back->mesh) == Approx(core::signed_volume(src->mesh)).epsilon(1e-6));
    auto v = core::validate(back->mesh);
    REQUIRE(v);
    CHECK(v->shells.size() == 1);
    CHECK(v->shells[0].genus == 2);
  }
  CHECK_FALSE(core::write_mesh(src->mesh, temp_path("x.dae")));
}

TEST_CASE("gzip-compressed files are inflated", "[io]") {
  auto src = core::read_file_bytes(test::model("real/stl/knot.stl"), std::size_t{1} << 30);
  REQUIRE(src);
  uLongf len = compressBound(static_cast<uLong>(src->size())) + 64;
  std::vector<Bytef> gz(len);
  z_stream s{};
  REQUIRE(deflateInit2(&s, 6, Z_DEFLATED, 15 + 16, 8, Z_DEFAULT_STRATEGY) == Z_OK);
  s.next_in = reinterpret_cast<Bytef*>(src->data());
  s.avail_in = static_cast<uInt>(src->size());
  s.next_out = gz.data();
  s.avail_out = static_cast<uInt>(gz.size());
  REQUIRE(deflate(&s, Z_FINISH) == Z_STREAM_END);
  gz.resize(s.total_out);
  deflateEnd(&s);
  std::span<const std::byte> view(reinterpret_cast<const std::byte*>(gz.data()), gz.size());
  auto r = core::read_mesh_from_memory(view, "knot.stl.gz");
  REQUIRE(r);
  CHECK(r->gzipped);
  CHECK(r->mesh.triangles.size() == 2880);
  // A corrupt stream is an error, not a crash.
  gz[gz.size() / 2] = static_cast<Bytef>(gz[gz.size() / 2] ^ 0xFF);
  gz.resize(gz.size() - 10);
  auto bad = core::read_mesh_from_memory(
      std::span<const std::byte>(reinterpret_cast<const std::byte*>(gz.data()), gz.size()), "bad.gz");
  REQUIRE_FALSE(bad);
  CHECK(bad.error().code == core::ErrorCode::Parse);
}
