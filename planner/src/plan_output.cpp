#include <moldcell/planner/plan_output.hpp>

#include <algorithm>
#include <bit>
#include <cctype>
#include <charconv>
#include <cstring>
#include <fstream>
#include <functional>
#include <iterator>
#include <limits>
#include <sstream>
#include <string>
#include <string_view>
#include <vector>

#include <fmt/format.h>

#include <moldcell/core/atomic_file.hpp>

namespace moldcell::planner {

static_assert(std::endian::native == std::endian::little, "the binary writers assume a little-endian host");

void describe(PlanOutputParams& p, core::FieldVisitor& v) {
  v.field("binary", p.binary);
}

std::array<std::uint8_t, 3> membrane_colour(MembraneKind kind) {
  if (kind == MembraneKind::Additional) return {230, 40, 40};
  return {0, 90, 255};
}

nlohmann::json materials_report(const core::CastingMaterialProfile& silicone,
                                const core::CastingMaterialProfile& resin) {
  return {{"silicone", core::to_json(silicone)}, {"resin", core::to_json(resin)}};
}

namespace {

using core::ErrorCode;

// The whole file in memory, written at the end through a temporary file and a rename, so that a
// failed or interrupted run never leaves a truncated file.
class Sink {
 public:
  explicit Sink(const std::filesystem::path& path) : path_(path) {}
  template <class T>
  void put(T v) {
    char bytes[sizeof(T)];
    std::memcpy(bytes, &v, sizeof(T));
    buf_.append(bytes, sizeof(T));
  }
  template <class... Args>
  void text(fmt::format_string<Args...> f, Args&&... args) {
    fmt::format_to(std::back_inserter(buf_), f, std::forward<Args>(args)...);
  }
  core::Result<void> finish() { return core::write_file_atomic(path_, buf_); }

 private:
  std::filesystem::path path_;
  std::string buf_;
};

core::Result<void> finish(Sink& sink, const std::filesystem::path&) {
  return sink.finish();
}

// ---------------------------------------------------------------------------------------------
// cut_layout.ply

constexpr std::string_view kPlyVertexProps =
    "property double x\nproperty double y\nproperty double z\nproperty uchar constraint\n";
constexpr std::string_view kPlyFaceProps =
    "property list uchar int vertex_indices\nproperty uchar red\nproperty uchar green\nproperty uchar blue\n"
    "property uchar kind\nproperty uint patch\n";

}  // namespace

core::Result<void> write_cut_layout_ply(const std::filesystem::path& path, const MembraneSurface& s,
                                        const PlanOutputParams& params) {
  const std::size_t nv = s.points.size(), nf = s.faces.size();
  if (s.point_constraint.size() != nv || s.face_kind.size() != nf || s.face_patch.size() != nf)
    return core::fail(ErrorCode::InvalidArgument,
                      path.string() + ": the membrane arrays do not match its faces and points");
  for (const auto& t : s.faces)
    for (auto i : t)
      if (i >= nv)
        return core::fail(ErrorCode::InvalidArgument,
                          fmt::format("{}: a face has the out-of-range index {}", path.string(), i));
  Sink out(path);
  out.text("ply\nformat {} 1.0\n", params.binary ? "binary_little_endian" : "ascii");
  out.text("comment moldcell cut layout: parting membranes blue, additional membranes red\n");
  out.text("comment kind 0 parting, 1 additional; constraint 0 interior, 1 on M, 2 on hull, 3 polyline\n");
  out.text("element vertex {}\n{}element face {}\n{}end_header\n", nv, kPlyVertexProps, nf, kPlyFaceProps);
  for (std::size_t v = 0; v < nv; ++v) {
    const auto& p = s.points[v];
    if (params.binary) {
      out.put(p.x), out.put(p.y), out.put(p.z), out.put(s.point_constraint[v]);
    } else {
      out.text("{} {} {} {}\n", p.x, p.y, p.z, int(s.point_constraint[v]));
    }
  }
  for (std::size_t f = 0; f < nf; ++f) {
    const auto& t = s.faces[f];
    const auto c = membrane_colour(MembraneKind(s.face_kind[f]));
    if (params.binary) {
      out.put(std::uint8_t(3));
      for (auto i : t) out.put(std::int32_t(i));
      for (auto ch : c) out.put(ch);
      out.put(s.face_kind[f]);
      out.put(s.face_patch[f]);
    } else {
      out.text("3 {} {} {} {} {} {} {} {}\n", t[0], t[1], t[2], c[0], c[1], c[2], int(s.face_kind[f]),
               s.face_patch[f]);
    }
  }
  return finish(out, path);
}

namespace {

// A cursor over the body of a PLY file; every read is bounds checked.
class PlyBody {
 public:
  PlyBody(std::string_view data, bool binary) : data_(data), binary_(binary) {}
  template <class T>
  bool read(T& value) {
    if (binary_) {
      if (data_.size() - pos_ < sizeof(T)) return false;
      std::memcpy(&value, data_.data() + pos_, sizeof(T));
      pos_ += sizeof(T);
      return true;
    }
    while (pos_ < data_.size() && std::isspace(static_cast<unsigned char>(data_[pos_]))) ++pos_;
    const char* first = data_.data() + pos_;
    const char* last = data_.data() + data_.size();
    if constexpr (std::is_floating_point_v<T>) {
      auto [ptr, ec] = std::from_chars(first, last, value);
      if (ec != std::errc()) return false;
      pos_ = std::size_t(ptr - data_.data());
    } else {
      long long wide = 0;
      auto [ptr, ec] = std::from_chars(first, last, wide);
      if (ec != std::errc() || wide < std::numeric_limits<T>::min() || wide > std::numeric_limits<T>::max())
        return false;
      value = T(wide);
      pos_ = std::size_t(ptr - data_.data());
    }
    return true;
  }

 private:
  std::string_view data_;
  bool binary_;
  std::size_t pos_ = 0;
};

}  // namespace

core::Result<MembraneSurface> read_cut_layout_ply(const std::filesystem::path& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) return core::fail(ErrorCode::FileNotFound, path.string() + ": cannot open the cut layout");
  const std::string data((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
  auto bad = [&](const std::string& what) {
    return core::fail(ErrorCode::Parse, path.string() + ": not a moldcell cut layout (" + what + ")");
  };
  const auto end = data.find("end_header\n");
  if (data.rfind("ply\n", 0) != 0 || end == std::string::npos) return bad("no PLY header");
  std::istringstream header(data.substr(0, end));
  std::string line, format, props_v, props_f;
  std::size_t nv = 0, nf = 0;
  int element = 0;
  while (std::getline(header, line)) {
    if (line.rfind("format ", 0) == 0) {
      format = line.substr(7);
    } else if (line.rfind("element vertex ", 0) == 0) {
      nv = std::stoull(line.substr(15));
      element = 1;
    } else if (line.rfind("element face ", 0) == 0) {
      nf = std::stoull(line.substr(13));
      element = 2;
    } else if (line.rfind("property ", 0) == 0) {
      (element == 1 ? props_v : props_f) += line + "\n";
    }
  }
  const bool binary = format == "binary_little_endian 1.0";
  if (!binary && format != "ascii 1.0") return bad("format " + format);
  if (props_v != kPlyVertexProps || props_f != kPlyFaceProps) return bad("unexpected properties");
  if (nv >= 0xffffffffu || nf > data.size()) return bad("implausible element counts");

  MembraneSurface s;
  s.points.resize(nv);
  s.point_constraint.resize(nv);
  s.faces.resize(nf);
  s.face_kind.resize(nf);
  s.face_patch.resize(nf);
  PlyBody body(std::string_view(data).substr(end + 11), binary);
  for (std::size_t v = 0; v < nv; ++v) {
    auto& p = s.points[v];
    if (!body.read(p.x) || !body.read(p.y) || !body.read(p.z) || !body.read(s.point_constraint[v]))
      return bad(fmt::format("vertex {} is truncated", v));
    if (s.point_constraint[v] > std::uint8_t(MembranePoint::Polyline))
      return bad(fmt::format("vertex {} has a bad constraint", v));
  }
  for (std::size_t f = 0; f < nf; ++f) {
    std::uint8_t n = 0, rgb[3];
    std::int32_t idx[3];
    if (!body.read(n) || n != 3) return bad(fmt::format("face {} is not a triangle", f));
    if (!body.read(idx[0]) || !body.read(idx[1]) || !body.read(idx[2]) || !body.read(rgb[0]) ||
        !body.read(rgb[1]) || !body.read(rgb[2]) || !body.read(s.face_kind[f]) || !body.read(s.face_patch[f]))
      return bad(fmt::format("face {} is truncated", f));
    for (int k = 0; k < 3; ++k) {
      if (idx[k] < 0 || std::size_t(idx[k]) >= nv)
        return bad(fmt::format("face {} has the bad index {}", f, idx[k]));
      s.faces[f][k] = std::uint32_t(idx[k]);
    }
    if (s.face_kind[f] > std::uint8_t(MembraneKind::Additional))
      return bad(fmt::format("face {} has a bad kind", f));
    s.patch_count = std::max(s.patch_count, s.face_patch[f] + 1);
  }
  return s;
}

// ---------------------------------------------------------------------------------------------
// volume.vtu

namespace {

struct VtuArray {
  const char* name;
  const char* type;  // VTK type name
  int components;
  std::size_t values;      // count of scalar values (tuples × components)
  std::size_t value_size;  // bytes per value
  // Writes all values; binary or as text separated by spaces.
  std::function<void(Sink&, bool)> write;
};

template <class T, class Get>
std::function<void(Sink&, bool)> values_writer(std::size_t n, Get get) {
  return [n, get](Sink& out, bool binary) {
    for (std::size_t i = 0; i < n; ++i) {
      const T v = get(i);
      if (binary) {
        out.put(v);
      } else {
        if constexpr (sizeof(T) == 1) {
          out.text("{}{}", int(v), (i + 1) % 24 == 0 ? '\n' : ' ');
        } else {
          out.text("{}{}", v, (i + 1) % 12 == 0 ? '\n' : ' ');
        }
      }
    }
  };
}

template <class T, class Get>
VtuArray make_array(const char* name, const char* type, int components, std::size_t values, Get get) {
  return {name, type, components, values, sizeof(T), values_writer<T>(values, get)};
}

}  // namespace

core::Result<void> write_volume_vtu(const std::filesystem::path& path, const TetVolume& volume,
                                    const VolumeLabels& labels, const EdgeCuts* cuts,
                                    const PlanOutputParams& params) {
  const std::size_t np = volume.points.size(), nt = volume.tets.size();
  auto sized = [](std::size_t have, std::size_t want) { return have == 0 || have == want; };
  if (volume.point_kind.size() != np || !sized(labels.point_side.size(), np) ||
      !sized(labels.tet_side.size(), nt) || !sized(labels.tet_piece.size(), nt) ||
      (cuts && (cuts->tet_edge_mask.size() != nt || !sized(cuts->tet_edge_kind.size(), nt))))
    return core::fail(ErrorCode::InvalidArgument,
                      path.string() + ": a label or cut array does not have one entry per point or tet");
  for (const auto& t : volume.tets)
    for (auto i : t)
      if (i >= np)
        return core::fail(ErrorCode::InvalidArgument,
                          fmt::format("{}: a tet has the out-of-range index {}", path.string(), i));

  std::vector<VtuArray> point_data, cell_data, points, cells;
  point_data.push_back(make_array<std::uint8_t>("point_kind", "UInt8", 1, np,
                                                [&](std::size_t i) { return volume.point_kind[i]; }));
  if (!labels.point_side.empty())
    point_data.push_back(make_array<std::uint8_t>("point_side", "UInt8", 1, np,
                                                  [&](std::size_t i) { return labels.point_side[i]; }));
  if (!labels.tet_side.empty())
    cell_data.push_back(
        make_array<std::uint8_t>("side", "UInt8", 1, nt, [&](std::size_t i) { return labels.tet_side[i]; }));
  if (!labels.tet_piece.empty())
    cell_data.push_back(make_array<std::int32_t>("piece", "Int32", 1, nt,
                                                 [&](std::size_t i) { return labels.tet_piece[i]; }));
  if (cuts) {
    cell_data.push_back(make_array<std::uint8_t>("cut_mask", "UInt8", 1, nt, [&](std::size_t i) {
      return std::uint8_t(cuts->tet_edge_mask[i] & 63);
    }));
    cell_data.push_back(make_array<std::uint8_t>("additional_mask", "UInt8", 1, nt, [&](std::size_t i) {
      return std::uint8_t(cuts->tet_edge_kind.empty() ? 0
                                                      : cuts->tet_edge_kind[i] & cuts->tet_edge_mask[i] & 63);
    }));
  }
  points.push_back(make_array<double>("Points", "Float64", 3, 3 * np,
                                      [&](std::size_t i) { return volume.points[i / 3][int(i % 3)]; }));
  cells.push_back(make_array<std::int64_t>("connectivity", "Int64", 1, 4 * nt, [&](std::size_t i) {
    return std::int64_t(volume.tets[i / 4][i % 4]);
  }));
  cells.push_back(make_array<std::int64_t>("offsets", "Int64", 1, nt,
                                           [](std::size_t i) { return std::int64_t(4 * (i + 1)); }));
  cells.push_back(
      make_array<std::uint8_t>("types", "UInt8", 1, nt, [](std::size_t) { return std::uint8_t(10); }));

  Sink out(path);
  const bool binary = params.binary;
  std::uint64_t offset = 0;
  std::vector<const VtuArray*> appended;
  auto section = [&](const char* tag, const std::vector<VtuArray>& arrays, const char* attrs) {
    out.text("      <{}{}>\n", tag, attrs);
    for (const auto& a : arrays) {
      out.text("        <DataArray type=\"{}\" Name=\"{}\"", a.type, a.name);
      if (a.components != 1) out.text(" NumberOfComponents=\"{}\"", a.components);
      if (binary) {
        out.text(" format=\"appended\" offset=\"{}\"/>\n", offset);
        offset += 8 + a.values * a.value_size;
        appended.push_back(&a);
      } else {
        out.text(" format=\"ascii\">\n");
        a.write(out, false);
        out.text("\n        </DataArray>\n");
      }
    }
    out.text("      </{}>\n", tag);
  };
  out.text("<?xml version=\"1.0\"?>\n");
  out.text("<!-- moldcell mold volume: tets of the silicone region O with side and piece labels -->\n");
  out.text(
      "<VTKFile type=\"UnstructuredGrid\" version=\"1.0\" byte_order=\"LittleEndian\" "
      "header_type=\"UInt64\">\n");
  out.text("  <UnstructuredGrid>\n    <Piece NumberOfPoints=\"{}\" NumberOfCells=\"{}\">\n", np, nt);
  section("PointData", point_data, " Scalars=\"point_kind\"");
  section("CellData", cell_data,
          cell_data.empty() ? "" : (labels.tet_side.empty() ? "" : " Scalars=\"side\""));
  section("Points", points, "");
  section("Cells", cells, "");
  out.text("    </Piece>\n  </UnstructuredGrid>\n");
  if (binary) {
    out.text("  <AppendedData encoding=\"raw\">\n   _");
    for (const auto* a : appended) {
      out.put(std::uint64_t(a->values * a->value_size));
      a->write(out, true);
    }
    out.text("\n  </AppendedData>\n");
  }
  out.text("</VTKFile>\n");
  return finish(out, path);
}

}  // namespace moldcell::planner
