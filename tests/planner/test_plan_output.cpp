// cut_layout.ply and volume.vtu: written, then parsed back independently of the writer; plan.json's
// materials read back with the profile reader.
#include <catch2/catch.hpp>

#include <cstring>
#include <filesystem>
#include <fstream>
#include <map>
#include <regex>
#include <sstream>
#include <string>

#include <unistd.h>

#include <moldcell/core/config.hpp>
#include <moldcell/core/mesh_io.hpp>
#include <moldcell/core/profiles.hpp>
#include <moldcell/planner/plan_output.hpp>

#include "membrane_grid.hpp"

using namespace moldcell;
using namespace moldcell::planner;
namespace fs = std::filesystem;

namespace {

fs::path temp_dir() {
  auto dir = fs::temp_directory_path() / ("moldcell_plan_output_" + std::to_string(::getpid()));
  fs::create_directories(dir);
  return dir;
}

std::string slurp(const fs::path& p) {
  std::ifstream in(p, std::ios::binary);
  return {std::istreambuf_iterator<char>(in), std::istreambuf_iterator<char>()};
}

template <class T>
T take(const std::string& data, std::size_t& pos) {
  REQUIRE(pos + sizeof(T) <= data.size());
  T v;
  std::memcpy(&v, data.data() + pos, sizeof(T));
  pos += sizeof(T);
  return v;
}

// Parting membrane (a tilted plane) and an open additional membrane on a grid with a hole.
struct Layout {
  test::Grid grid = test::make_grid(6, 2, 4);
  EdgeCuts cuts;
  MembraneSurface surface;
};

Layout make_layout() {
  Layout l;
  const auto& P = l.grid.volume.points;
  l.cuts = test::cuts_from_edges(l.grid.volume, [&](std::uint32_t a, std::uint32_t b) {
    auto side = [&](const core::Vec3& p) { return p.z + 0.2 * p.x > 3.7; };
    if (side(P[a]) != side(P[b])) return 1;
    if ((P[a].x > 3.5) != (P[b].x > 3.5) && P[a].y < 2.5 && P[b].y < 2.5) return 2;
    return 0;
  });
  auto s = extract_membranes(l.grid.volume, l.cuts);
  REQUIRE(s);
  l.surface = std::move(*s);
  return l;
}

}  // namespace

TEST_CASE("cut_layout.ply: binary file parses back with kinds, colours and patches", "[plan_output]") {
  const auto l = make_layout();
  const auto& s = l.surface;
  REQUIRE(std::count(s.face_kind.begin(), s.face_kind.end(), std::uint8_t(MembraneKind::Additional)) > 0);
  REQUIRE(std::count(s.face_kind.begin(), s.face_kind.end(), std::uint8_t(MembraneKind::Parting)) > 0);
  const auto path = temp_dir() / "cut_layout.ply";
  REQUIRE(write_cut_layout_ply(path, s));
  const auto data = slurp(path);
  const auto end = data.find("end_header\n");
  REQUIRE(end != std::string::npos);
  const std::string header = data.substr(0, end);
  CHECK(header.rfind("ply\nformat binary_little_endian 1.0\n", 0) == 0);
  CHECK(header.find("element vertex " + std::to_string(s.points.size()) + "\n") != std::string::npos);
  CHECK(header.find("element face " + std::to_string(s.faces.size()) + "\n") != std::string::npos);
  CHECK(header.find("property list uchar int vertex_indices\nproperty uchar red\nproperty uchar "
                    "green\nproperty uchar blue\n") != std::string::npos);
  std::size_t pos = end + 11;
  for (std::size_t v = 0; v < s.points.size(); ++v) {
    const core::Vec3 p{take<double>(data, pos), take<double>(data, pos), take<double>(data, pos)};
    CHECK(p == s.points[v]);
    CHECK(take<std::uint8_t>(data, pos) == s.point_constraint[v]);
  }
  for (std::size_t f = 0; f < s.faces.size(); ++f) {
    REQUIRE(take<std::uint8_t>(data, pos) == 3);
    for (int k = 0; k < 3; ++k) CHECK(take<std::int32_t>(data, pos) == std::int32_t(s.faces[f][k]));
    const int r = take<std::uint8_t>(data, pos), g = take<std::uint8_t>(data, pos),
              b = take<std::uint8_t>(data, pos);
    const auto kind = take<std::uint8_t>(data, pos);
    CHECK(kind == s.face_kind[f]);
    if (kind == std::uint8_t(MembraneKind::Parting))
      CHECK((b > 200 && r < 50));  // blue
    else
      CHECK((r > 200 && b < 50));  // red
    (void)g;
    CHECK(take<std::uint32_t>(data, pos) == s.face_patch[f]);
  }
  CHECK(pos == data.size());

  // The library reader gives the same surface back; so does a generic PLY reader (core).
  auto back = read_cut_layout_ply(path);
  REQUIRE(back);
  CHECK(back->points == s.points);
  CHECK(back->faces == s.faces);
  CHECK(back->face_kind == s.face_kind);
  CHECK(back->face_patch == s.face_patch);
  CHECK(back->point_constraint == s.point_constraint);
  CHECK(back->patch_count == s.patch_count);
  auto mesh = core::read_mesh(path);
  REQUIRE(mesh);
  CHECK(mesh->mesh.triangles.size() == s.faces.size());
}

TEST_CASE("cut_layout.ply: ASCII file parses back", "[plan_output]") {
  const auto l = make_layout();
  const auto& s = l.surface;
  const auto path = temp_dir() / "cut_layout_ascii.ply";
  REQUIRE(write_cut_layout_ply(path, s, {.binary = false}));
  std::istringstream in(slurp(path));
  std::string line;
  std::size_t header_lines = 0;
  while (std::getline(in, line) && line != "end_header") ++header_lines;
  CHECK(header_lines > 10);
  for (std::size_t v = 0; v < s.points.size(); ++v) {
    double x, y, z;
    int c;
    REQUIRE(in >> x >> y >> z >> c);
    CHECK(core::Vec3{x, y, z} == s.points[v]);  // shortest round-trip formatting
    CHECK(c == s.point_constraint[v]);
  }
  for (std::size_t f = 0; f < s.faces.size(); ++f) {
    int n, a, b, c, r, g, bl, kind;
    unsigned patch;
    REQUIRE(in >> n >> a >> b >> c >> r >> g >> bl >> kind >> patch);
    CHECK(n == 3);
    CHECK(std::array<std::uint32_t, 3>{std::uint32_t(a), std::uint32_t(b), std::uint32_t(c)} == s.faces[f]);
    const auto want = membrane_colour(MembraneKind(s.face_kind[f]));
    CHECK(std::array<int, 3>{r, g, bl} == std::array<int, 3>{want[0], want[1], want[2]});
    CHECK(kind == s.face_kind[f]);
    CHECK(patch == s.face_patch[f]);
  }
  std::string rest;
  CHECK_FALSE(in >> rest);
  auto back = read_cut_layout_ply(path);
  REQUIRE(back);
  CHECK(back->faces == s.faces);
  CHECK(back->points == s.points);
}

TEST_CASE("cut_layout.ply: bad files are errors, not crashes", "[plan_output]") {
  const auto l = make_layout();
  const auto dir = temp_dir();
  CHECK(read_cut_layout_ply(dir / "missing.ply").error().code == core::ErrorCode::FileNotFound);
  REQUIRE(write_cut_layout_ply(dir / "full.ply", l.surface));
  const auto data = slurp(dir / "full.ply");
  { std::ofstream(dir / "truncated.ply", std::ios::binary) << data.substr(0, data.size() - 7); }
  auto t = read_cut_layout_ply(dir / "truncated.ply");
  REQUIRE_FALSE(t);
  CHECK(t.error().code == core::ErrorCode::Parse);
  core::Mesh plain;
  plain.vertices = {{0, 0, 0}, {1, 0, 0}, {0, 1, 0}};
  plain.triangles = {{0, 1, 2}};
  REQUIRE(core::write_mesh(plain, dir / "plain.ply"));
  auto p = read_cut_layout_ply(dir / "plain.ply");
  REQUIRE_FALSE(p);
  CHECK(p.error().code == core::ErrorCode::Parse);
  // A face index beyond the vertices.
  auto s = l.surface;
  const auto path = dir / "bad_index.ply";
  REQUIRE(write_cut_layout_ply(path, s, {.binary = false}));
  auto text = slurp(path);
  const auto at = text.rfind("\n3 ");
  text.replace(at + 3, text.find(' ', at + 3) - (at + 3), "999999");
  std::ofstream(path, std::ios::binary) << text;
  CHECK(read_cut_layout_ply(path).error().code == core::ErrorCode::Parse);
  // Writers refuse inconsistent input and unwritable paths.
  s.face_patch.pop_back();
  CHECK(write_cut_layout_ply(dir / "x.ply", s).error().code == core::ErrorCode::InvalidArgument);
  CHECK(write_cut_layout_ply(dir / "no" / "such" / "dir.ply", l.surface).error().code == core::ErrorCode::Io);
}

namespace {

struct VtuArrayInfo {
  std::string type;
  int components = 1;
  std::uint64_t offset = 0;
  std::string ascii;  // inline values for ASCII files
};

struct ParsedVtu {
  std::size_t points = 0, cells = 0;
  std::map<std::string, VtuArrayInfo> arrays;
  std::string appended;  // bytes after '_'
};

ParsedVtu parse_vtu(const std::string& data) {
  ParsedVtu v;
  std::smatch m;
  REQUIRE(std::regex_search(data, m, std::regex("NumberOfPoints=\"(\\d+)\" NumberOfCells=\"(\\d+)\"")));
  v.points = std::stoull(m[1]);
  v.cells = std::stoull(m[2]);
  CHECK(data.find("<VTKFile type=\"UnstructuredGrid\"") != std::string::npos);
  const std::regex array_re(
      "<DataArray type=\"(\\w+)\" Name=\"(\\w+)\"( NumberOfComponents=\"(\\d+)\")? format=\"(\\w+)\"( "
      "offset=\"(\\d+)\"/>|>([^<]*)</DataArray>)");
  const auto app = data.find("<AppendedData encoding=\"raw\">");
  const std::string xml = app == std::string::npos ? data : data.substr(0, app);
  for (auto it = std::sregex_iterator(xml.begin(), xml.end(), array_re); it != std::sregex_iterator(); ++it) {
    VtuArrayInfo a;
    a.type = (*it)[1];
    if ((*it)[4].matched) a.components = std::stoi((*it)[4]);
    if ((*it)[7].matched) a.offset = std::stoull((*it)[7]);
    a.ascii = (*it)[8];
    v.arrays[(*it)[2]] = a;
  }
  if (app != std::string::npos) v.appended = data.substr(data.find('_', app) + 1);
  return v;
}

// The values of an array as doubles (exact for every type written here).
std::vector<double> values(const ParsedVtu& v, const std::string& name) {
  INFO("array " << name);
  REQUIRE(v.arrays.count(name));
  const auto& a = v.arrays.at(name);
  std::vector<double> out;
  if (v.appended.empty()) {
    std::istringstream in(a.ascii);
    double x;
    while (in >> x) out.push_back(x);
    return out;
  }
  std::size_t pos = a.offset;
  const auto bytes = take<std::uint64_t>(v.appended, pos);
  const std::size_t size = a.type == "UInt8" ? 1 : (a.type == "Int32" ? 4 : 8);
  REQUIRE(bytes % size == 0);
  for (std::size_t i = 0; i < bytes / size; ++i) {
    if (a.type == "UInt8")
      out.push_back(take<std::uint8_t>(v.appended, pos));
    else if (a.type == "Int32")
      out.push_back(take<std::int32_t>(v.appended, pos));
    else if (a.type == "Int64")
      out.push_back(double(take<std::int64_t>(v.appended, pos)));
    else
      out.push_back(take<double>(v.appended, pos));
  }
  return out;
}

}  // namespace

TEST_CASE("volume.vtu: tets, side and piece labels and cut masks parse back", "[plan_output]") {
  const auto l = make_layout();
  const auto& vol = l.grid.volume;
  VolumeLabels labels;
  for (const auto& t : vol.tets) {
    const double z = (vol.points[t[0]].z + vol.points[t[1]].z + vol.points[t[2]].z + vol.points[t[3]].z) / 4;
    labels.tet_side.push_back(z > 3 ? 1 : 2);
    labels.tet_piece.push_back(z > 3 ? 0 : (z > 1.5 ? 1 : 2));
  }
  for (const auto& p : vol.points) labels.point_side.push_back(p.z > 3 ? 1 : 2);
  labels.piece_count = 3;
  for (bool binary : {true, false}) {
    INFO("binary " << binary);
    const auto path = temp_dir() / (binary ? "volume.vtu" : "volume_ascii.vtu");
    REQUIRE(write_volume_vtu(path, vol, labels, &l.cuts, {.binary = binary}));
    const auto v = parse_vtu(slurp(path));
    CHECK(v.points == vol.points.size());
    CHECK(v.cells == vol.tets.size());
    CHECK(binary == !v.appended.empty());
    const auto types = values(v, "types");
    REQUIRE(types.size() == vol.tets.size());
    CHECK(std::all_of(types.begin(), types.end(), [](double t) { return t == 10; }));
    const auto conn = values(v, "connectivity");
    const auto offs = values(v, "offsets");
    REQUIRE(conn.size() == 4 * vol.tets.size());
    REQUIRE(offs.size() == vol.tets.size());
    const auto side = values(v, "side"), piece = values(v, "piece"), mask = values(v, "cut_mask"),
               add = values(v, "additional_mask");
    for (std::size_t t = 0; t < vol.tets.size(); ++t) {
      for (int k = 0; k < 4; ++k) CHECK(conn[4 * t + k] == vol.tets[t][k]);
      CHECK(offs[t] == 4.0 * (t + 1));
      CHECK(side[t] == labels.tet_side[t]);
      CHECK(piece[t] == labels.tet_piece[t]);
      CHECK(mask[t] == l.cuts.tet_edge_mask[t]);
      CHECK(add[t] == (l.cuts.tet_edge_kind[t] & l.cuts.tet_edge_mask[t]));
    }
    const auto pts = values(v, "Points");
    REQUIRE(pts.size() == 3 * vol.points.size());
    CHECK(v.arrays.at("Points").components == 3);
    const auto kind = values(v, "point_kind"), pside = values(v, "point_side");
    for (std::size_t p = 0; p < vol.points.size(); ++p) {
      CHECK(core::Vec3{pts[3 * p], pts[3 * p + 1], pts[3 * p + 2]} == vol.points[p]);
      CHECK(kind[p] == vol.point_kind[p]);
      CHECK(pside[p] == labels.point_side[p]);
    }
  }
}

TEST_CASE("volume.vtu: unlabelled volumes leave the label arrays out, bad sizes are refused",
          "[plan_output]") {
  const auto grid = test::make_grid(2);
  const auto path = temp_dir() / "bare.vtu";
  REQUIRE(write_volume_vtu(path, grid.volume, {}));
  const auto v = parse_vtu(slurp(path));
  CHECK(v.arrays.count("point_kind") == 1);
  CHECK(v.arrays.count("side") == 0);
  CHECK(v.arrays.count("cut_mask") == 0);
  VolumeLabels bad;
  bad.tet_side.assign(grid.volume.tets.size() + 1, 1);
  CHECK(write_volume_vtu(path, grid.volume, bad).error().code == core::ErrorCode::InvalidArgument);
  EdgeCuts cuts;
  CHECK(write_volume_vtu(path, grid.volume, {}, &cuts).error().code == core::ErrorCode::InvalidArgument);
}

TEST_CASE("plan.json materials: every profile field, read back by the profile reader", "[plan_output]") {
  // Every field off its default, so that a field the report left out would read back as the
  // default and differ.
  core::CastingMaterialProfile silicone;
  silicone.name = "Test silicone";
  silicone.density_g_cm3 = 1.17;
  silicone.mix_ratio_a_per_b = 10;
  silicone.pot_life_min = 33;
  silicone.cure_time_min = 360;
  silicone.viscosity_mpas = 12000;
  silicone.shrinkage_percent = 0.05;
  silicone.degas = false;
  silicone.peak_exotherm_c = 1;
  silicone.waste_percent = 15;
  core::CastingMaterialProfile resin = core::default_resin();
  resin.name = "Test resin";
  resin.pot_life_min = 7;
  const nlohmann::json j = materials_report(silicone, resin);
  REQUIRE(j.is_object());
  CHECK(j.size() == 2);
  for (const auto& [kind, want] : {std::pair{"silicone", silicone}, std::pair{"resin", resin}}) {
    INFO(kind);
    REQUIRE(j.contains(kind));
    // The keys of the profile files, all of them.
    CHECK(j[kind].size() == core::to_json(core::CastingMaterialProfile{}).size());
    auto back = core::read_config<core::CastingMaterialProfile>(j[kind], kind);
    REQUIRE(back);
    CHECK(core::to_json(*back) == core::to_json(want));
    CHECK(back->name == want.name);
    CHECK(back->kind == kind);
    CHECK(back->pot_life_min == want.pot_life_min);
    CHECK(back->degas == want.degas);
  }
  CHECK(j["silicone"]["viscosity_mpas"] == 12000.0);
}
