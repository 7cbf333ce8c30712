// Mesh readers and writers. Every reader works on an in-memory byte span, checks every count
// against the bytes that are actually there before allocating, and never reads past the end.

#include <moldcell/core/mesh_io.hpp>

#include <moldcell/core/atomic_file.hpp>

#include <algorithm>
#include <bit>
#include <charconv>
#include <cstring>
#include <fstream>
#include <optional>
#include <sstream>
#include <string_view>

#include <fmt/format.h>
#include <zlib.h>

namespace moldcell::core {
namespace {

using Bytes = std::span<const std::byte>;

std::string_view as_text(Bytes b) {
  return {reinterpret_cast<const char*>(b.data()), b.size()};
}

bool is_gzip(Bytes b) {
  return b.size() >= 2 && b[0] == std::byte{0x1f} && b[1] == std::byte{0x8b};
}

Result<std::vector<std::byte>> gunzip(Bytes in, std::size_t max_bytes, const std::string& name) {
  z_stream s{};
  if (inflateInit2(&s, 15 + 32) != Z_OK)
    return fail(ErrorCode::Internal, name + ": zlib failed to initialise");
  std::vector<std::byte> out;
  out.resize(std::max<std::size_t>(in.size() * 4, 1 << 16));
  s.next_in = reinterpret_cast<Bytef*>(const_cast<std::byte*>(in.data()));
  s.avail_in = static_cast<uInt>(in.size());
  int rc = Z_OK;
  while (true) {
    if (s.total_out == out.size()) {
      if (out.size() >= max_bytes) {
        inflateEnd(&s);
        return fail(ErrorCode::Parse, fmt::format("{}: decompresses to more than {} bytes", name, max_bytes));
      }
      out.resize(std::min(out.size() * 2, max_bytes));
    }
    s.next_out = reinterpret_cast<Bytef*>(out.data() + s.total_out);
    s.avail_out = static_cast<uInt>(out.size() - s.total_out);
    rc = inflate(&s, Z_NO_FLUSH);
    if (rc == Z_STREAM_END) break;
    if (rc != Z_OK && rc != Z_BUF_ERROR) break;
    if (rc == Z_BUF_ERROR && s.avail_in == 0) break;
  }
  const auto total = s.total_out;
  inflateEnd(&s);
  if (rc != Z_STREAM_END) return fail(ErrorCode::Parse, name + ": the gzip stream is corrupt or truncated");
  out.resize(total);
  return out;
}

// ---------------------------------------------------------------------------------------------
// Text tokenising shared by the ASCII formats.

class TextCursor {
 public:
  explicit TextCursor(std::string_view text) : text_(text) {}

  bool at_end() const { return pos_ >= text_.size(); }
  std::size_t line() const { return line_; }

  /// Next whitespace-separated token on any line.
  std::string_view token() {
    skip_space(true);
    return take_token();
  }
  /// Next token on the current line, or empty at the end of the line.
  std::string_view token_on_line() {
    skip_space(false);
    return take_token();
  }
  /// The rest of the current line (without the newline), moving past it.
  std::string_view rest_of_line() {
    const auto start = pos_;
    while (pos_ < text_.size() && text_[pos_] != '\n') ++pos_;
    auto r = text_.substr(start, pos_ - start);
    if (pos_ < text_.size()) {
      ++pos_;
      ++line_;
    }
    if (!r.empty() && r.back() == '\r') r.remove_suffix(1);
    return r;
  }

 private:
  void skip_space(bool newlines) {
    while (pos_ < text_.size()) {
      const char c = text_[pos_];
      if (c == '\n') {
        if (!newlines) return;
        ++line_;
      } else if (c != ' ' && c != '\t' && c != '\r' && c != '\f' && c != '\v') {
        return;
      }
      ++pos_;
    }
  }
  std::string_view take_token() {
    const auto start = pos_;
    while (pos_ < text_.size()) {
      const char c = text_[pos_];
      if (c == ' ' || c == '\t' || c == '\r' || c == '\n' || c == '\f' || c == '\v') break;
      ++pos_;
    }
    return text_.substr(start, pos_ - start);
  }

  std::string_view text_;
  std::size_t pos_ = 0;
  std::size_t line_ = 1;
};

std::optional<double> parse_double(std::string_view s) {
  double v = 0;
  // from_chars does not accept a leading '+'.
  if (!s.empty() && s.front() == '+') s.remove_prefix(1);
  auto [p, ec] = std::from_chars(s.data(), s.data() + s.size(), v);
  if (ec != std::errc() || p != s.data() + s.size()) return std::nullopt;
  return v;
}

std::optional<long long> parse_int(std::string_view s) {
  long long v = 0;
  if (!s.empty() && s.front() == '+') s.remove_prefix(1);
  auto [p, ec] = std::from_chars(s.data(), s.data() + s.size(), v);
  if (ec != std::errc() || p != s.data() + s.size()) return std::nullopt;
  return v;
}

bool iequals(std::string_view a, std::string_view b) {
  return a.size() == b.size() && std::equal(a.begin(), a.end(), b.begin(), [](char x, char y) {
           return std::tolower(x) == std::tolower(y);
         });
}

// Collects triangles, dropping those with non-finite or out-of-range vertices, and records how
// many were dropped for one warning per kind.
struct SoupBuilder {
  Mesh mesh;
  std::size_t non_finite_dropped = 0;

  void add_polygon(std::span<const std::uint32_t> poly) {
    for (std::size_t i = 1; i + 1 < poly.size(); ++i)
      mesh.triangles.push_back({poly[0], poly[i], poly[i + 1]});
  }

  /// Removes triangles touching a non-finite vertex.
  void drop_non_finite() {
    std::vector<bool> bad(mesh.vertices.size());
    bool any = false;
    for (std::size_t i = 0; i < mesh.vertices.size(); ++i)
      if (!is_finite(mesh.vertices[i])) any = bad[i] = true;
    if (!any) return;
    const auto before = mesh.triangles.size();
    std::erase_if(mesh.triangles, [&](const Triangle& t) { return bad[t[0]] || bad[t[1]] || bad[t[2]]; });
    non_finite_dropped += before - mesh.triangles.size();
  }
};

Result<void> finish(SoupBuilder& b, ReadMeshResult& r, const std::string& name,
                    const ReadMeshParams& params) {
  std::size_t bad_vertices = 0;
  for (const auto& v : b.mesh.vertices) bad_vertices += !is_finite(v);
  if (bad_vertices > 0) {
    if (!params.drop_non_finite)
      return fail(
          ErrorCode::Parse,
          fmt::format("{}: {} vertices have non-finite coordinates (NaN or infinity)", name, bad_vertices));
    b.drop_non_finite();
    if (b.non_finite_dropped > 0)
      r.warnings.push_back(fmt::format("dropped {} triangles with non-finite coordinates (NaN or infinity)",
                                       b.non_finite_dropped));
  }
  r.file_vertices = b.mesh.vertices.size();
  r.mesh = std::move(b.mesh);
  compact_vertices(r.mesh);
  if (r.mesh.triangles.empty())
    return fail(ErrorCode::InvalidMesh, name + ": the file contains no usable triangles");
  return {};
}

// ---------------------------------------------------------------------------------------------
// STL

bool looks_like_ascii_stl(Bytes b) {
  auto t = as_text(b);
  const auto first = t.find_first_not_of(" \t\r\n");
  if (first == std::string_view::npos || t.substr(first, 5) != "solid") return false;
  // Binary files often start with "solid" too: real text has no control bytes.
  const auto probe = t.substr(0, std::min<std::size_t>(t.size(), 4096));
  for (unsigned char c : probe)
    if (c < 9 || (c > 13 && c < 32) || c == 127) return false;
  return probe.find("facet") != std::string_view::npos || probe.find("endsolid") != std::string_view::npos;
}

Result<SoupBuilder> read_stl_binary(Bytes b, ReadMeshResult& r, const std::string& name) {
  if (b.size() < 84) return fail(ErrorCode::Parse, name + ": too short for a binary STL (under 84 bytes)");
  std::uint32_t declared = 0;
  std::memcpy(&declared, b.data() + 80, 4);
  if constexpr (std::endian::native == std::endian::big) declared = __builtin_bswap32(declared);
  const std::size_t available = (b.size() - 84) / 50;
  const std::size_t remainder = (b.size() - 84) % 50;
  std::size_t count = declared;
  if (declared > available) {
    if (remainder != 0)
      return fail(ErrorCode::Parse,
                  fmt::format("{}: truncated binary STL: the header promises {} triangles ({} bytes) but the "
                              "file ends after {} bytes, inside record {}",
                              name, declared, 84 + 50ull * declared, b.size(), available + 1));
    r.warnings.push_back(fmt::format("the header says {} triangles but the file holds {}; read {}", declared,
                                     available, available));
    count = available;
  } else if (declared < available) {
    r.warnings.push_back(fmt::format("the header says {} triangles but {} bytes follow them; read {}",
                                     declared, b.size() - 84 - 50 * std::size_t{declared}, declared));
  }
  SoupBuilder sb;
  sb.mesh.vertices.reserve(count * 3);
  sb.mesh.triangles.reserve(count);
  const std::byte* p = b.data() + 84;
  for (std::size_t i = 0; i < count; ++i, p += 50) {
    const auto base = static_cast<std::uint32_t>(sb.mesh.vertices.size());
    for (int k = 0; k < 3; ++k) {
      float xyz[3];
      std::memcpy(xyz, p + 12 + 12 * k, 12);
      if constexpr (std::endian::native == std::endian::big)
        for (auto& f : xyz) f = std::bit_cast<float>(__builtin_bswap32(std::bit_cast<std::uint32_t>(f)));
      sb.mesh.vertices.push_back({xyz[0], xyz[1], xyz[2]});
    }
    sb.mesh.triangles.push_back({base, base + 1, base + 2});
  }
  r.format = MeshFormat::StlBinary;
  return sb;
}

Result<SoupBuilder> read_stl_ascii(Bytes b, const std::string& name) {
  TextCursor c(as_text(b));
  SoupBuilder sb;
  std::vector<std::uint32_t> poly;
  auto expect = [&](std::string_view want) -> Result<void> {
    const auto tok = c.token();
    if (!iequals(tok, want))
      return fail(ErrorCode::Parse,
                  fmt::format("{}: line {}: expected \"{}\" but found \"{}\"", name, c.line(), want,
                              tok.empty() ? "end of file" : std::string(tok)));
    return {};
  };
  while (true) {
    const auto tok = c.token();
    if (tok.empty()) break;
    if (iequals(tok, "solid")) {
      c.rest_of_line();
      continue;
    }
    if (iequals(tok, "endsolid")) {
      c.rest_of_line();
      continue;
    }
    if (!iequals(tok, "facet"))
      return fail(ErrorCode::Parse,
                  fmt::format("{}: line {}: expected \"facet\" but found \"{}\"", name, c.line(), tok));
    if (auto e = expect("normal"); !e) return tl::unexpected(e.error());
    for (int k = 0; k < 3; ++k) c.token();  // stored normals are ignored: they are recomputed
    if (auto e = expect("outer"); !e) return tl::unexpected(e.error());
    if (auto e = expect("loop"); !e) return tl::unexpected(e.error());
    poly.clear();
    while (true) {
      const auto t = c.token();
      if (iequals(t, "endloop")) break;
      if (!iequals(t, "vertex"))
        return fail(ErrorCode::Parse,
                    fmt::format("{}: line {}: expected \"vertex\" or \"endloop\" but found \"{}\"", name,
                                c.line(), t.empty() ? "end of file" : std::string(t)));
      Vec3 v;
      for (int k = 0; k < 3; ++k) {
        const auto num = c.token();
        const auto d = parse_double(num);
        if (!d)
          return fail(ErrorCode::Parse,
                      fmt::format("{}: line {}: \"{}\" is not a number", name, c.line(), std::string(num)));
        v[k] = *d;
      }
      poly.push_back(static_cast<std::uint32_t>(sb.mesh.vertices.size()));
      sb.mesh.vertices.push_back(v);
    }
    if (auto e = expect("endfacet"); !e) return tl::unexpected(e.error());
    if (poly.size() < 3)
      return fail(ErrorCode::Parse,
                  fmt::format("{}: line {}: a facet has fewer than 3 vertices", name, c.line()));
    sb.add_polygon(poly);
  }
  return sb;
}

// ---------------------------------------------------------------------------------------------
// OBJ

Result<SoupBuilder> read_obj(Bytes b, const std::string& name) {
  TextCursor c(as_text(b));
  SoupBuilder sb;
  struct Face {
    std::size_t line;
    std::size_t first, count;  // into refs
  };
  std::vector<long long> refs;
  std::vector<Face> faces;
  while (!c.at_end()) {
    const auto key = c.token_on_line();
    if (key == "v") {
      Vec3 v;
      for (int k = 0; k < 3; ++k) {
        const auto t = c.token_on_line();
        const auto d = parse_double(t);
        if (!d)
          return fail(ErrorCode::Parse, fmt::format("{}: line {}: vertex coordinate \"{}\" is not a number",
                                                    name, c.line(), t));
        v[k] = *d;
      }
      sb.mesh.vertices.push_back(v);
    } else if (key == "f") {
      Face f{c.line(), refs.size(), 0};
      while (true) {
        auto t = c.token_on_line();
        if (t.empty()) break;
        t = t.substr(0, t.find('/'));
        const auto idx = parse_int(t);
        if (!idx || *idx == 0)
          return fail(ErrorCode::Parse, fmt::format("{}: line {}: bad face index \"{}\"", name, c.line(), t));
        // Negative indices count back from the vertices defined so far.
        refs.push_back(*idx < 0 ? static_cast<long long>(sb.mesh.vertices.size()) + *idx : *idx - 1);
        ++f.count;
      }
      if (f.count < 3)
        return fail(ErrorCode::Parse,
                    fmt::format("{}: line {}: a face has fewer than 3 vertices", name, c.line()));
      faces.push_back(f);
    }
    c.rest_of_line();
  }
  std::vector<std::uint32_t> poly;
  const auto nv = static_cast<long long>(sb.mesh.vertices.size());
  for (const auto& f : faces) {
    poly.clear();
    for (std::size_t i = 0; i < f.count; ++i) {
      const long long r = refs[f.first + i];
      if (r < 0 || r >= nv)
        return fail(ErrorCode::Parse,
                    fmt::format("{}: line {}: face refers to vertex {} but the file defines {} vertices",
                                name, f.line, r + 1, nv));
      poly.push_back(static_cast<std::uint32_t>(r));
    }
    sb.add_polygon(poly);
  }
  return sb;
}

// ---------------------------------------------------------------------------------------------
// OFF

Result<SoupBuilder> read_off(Bytes b, const std::string& name) {
  TextCursor c(as_text(b));
  // Tokens, skipping '#' comments.
  auto next = [&]() -> std::string_view {
    while (true) {
      auto t = c.token();
      if (t.empty() || t.front() != '#') return t;
      c.rest_of_line();
    }
  };
  const auto magic = next();
  if (magic.find("OFF") == std::string_view::npos)
    return fail(ErrorCode::Parse, name + ": not an OFF file (no OFF header)");
  if (magic.find('4') != std::string_view::npos || magic.find('n') != std::string_view::npos)
    return fail(ErrorCode::Unsupported,
                fmt::format("{}: the {} variant of OFF is not supported", name, magic));
  const bool colours = magic.find('C') != std::string_view::npos;
  const bool normals = magic.find('N') != std::string_view::npos;
  const bool texcoords = magic.find("ST") != std::string_view::npos;
  auto t = next();
  if (iequals(t, "BINARY")) return fail(ErrorCode::Unsupported, name + ": binary OFF is not supported");
  const auto nv = parse_int(t);
  const auto nf = parse_int(next());
  const auto ne = parse_int(next());
  if (!nv || !nf || !ne || *nv < 0 || *nf < 0)
    return fail(ErrorCode::Parse, name + ": the OFF header counts are not numbers");
  // Each vertex needs at least 6 bytes of text, each face 8: refuse counts the file cannot hold.
  if (static_cast<unsigned long long>(*nv) > b.size() / 6 ||
      static_cast<unsigned long long>(*nf) > b.size() / 8)
    return fail(ErrorCode::Parse,
                fmt::format("{}: the header declares {} vertices and {} faces, more than the file can hold",
                            name, *nv, *nf));
  SoupBuilder sb;
  sb.mesh.vertices.resize(static_cast<std::size_t>(*nv));
  const int extra = (normals ? 3 : 0) + (colours ? 4 : 0) + (texcoords ? 2 : 0);
  for (auto& v : sb.mesh.vertices) {
    for (int k = 0; k < 3; ++k) {
      const auto tok = next();
      const auto d = parse_double(tok);
      if (!d)
        return fail(ErrorCode::Parse,
                    fmt::format("{}: line {}: \"{}\" is not a number", name, c.line(), tok));
      v[k] = *d;
    }
    if (extra > 0) c.rest_of_line();
  }
  std::vector<std::uint32_t> poly;
  for (long long f = 0; f < *nf; ++f) {
    const auto tok = next();
    const auto n = parse_int(tok);
    if (!n || *n < 3 || *n > 1000000)
      return fail(ErrorCode::Parse, fmt::format("{}: line {}: bad face size \"{}\"", name, c.line(), tok));
    poly.clear();
    for (long long i = 0; i < *n; ++i) {
      const auto it = next();
      const auto idx = parse_int(it);
      if (!idx || *idx < 0 || *idx >= *nv)
        return fail(ErrorCode::Parse, fmt::format("{}: line {}: face index \"{}\" is outside 0..{}", name,
                                                  c.line(), it, *nv - 1));
      poly.push_back(static_cast<std::uint32_t>(*idx));
    }
    c.rest_of_line();  // optional per-face colour
    sb.add_polygon(poly);
  }
  return sb;
}

// ---------------------------------------------------------------------------------------------
// PLY

enum class PlyType { Int8, UInt8, Int16, UInt16, Int32, UInt32, Float32, Float64 };

std::optional<PlyType> ply_type(std::string_view s) {
  if (s == "char" || s == "int8") return PlyType::Int8;
  if (s == "uchar" || s == "uint8") return PlyType::UInt8;
  if (s == "short" || s == "int16") return PlyType::Int16;
  if (s == "ushort" || s == "uint16") return PlyType::UInt16;
  if (s == "int" || s == "int32") return PlyType::Int32;
  if (s == "uint" || s == "uint32") return PlyType::UInt32;
  if (s == "float" || s == "float32") return PlyType::Float32;
  if (s == "double" || s == "float64") return PlyType::Float64;
  return std::nullopt;
}

int ply_size(PlyType t) {
  switch (t) {
    case PlyType::Int8:
    case PlyType::UInt8:
      return 1;
    case PlyType::Int16:
    case PlyType::UInt16:
      return 2;
    case PlyType::Int32:
    case PlyType::UInt32:
    case PlyType::Float32:
      return 4;
    case PlyType::Float64:
      return 8;
  }
  return 1;
}

struct PlyProperty {
  std::string name;
  PlyType type = PlyType::Float32;
  bool is_list = false;
  PlyType count_type = PlyType::UInt8;
};

struct PlyElement {
  std::string name;
  std::uint64_t count = 0;
  std::vector<PlyProperty> properties;
};

// Reads scalar values from either an ASCII token stream or binary bytes.
class PlyReader {
 public:
  PlyReader(Bytes body, int format, const std::string& name)
      : body_(body), format_(format), text_(as_text(body)), name_(name) {}

  std::optional<double> read(PlyType t) {
    if (format_ == 0) {
      const auto tok = text_.token();
      if (tok.empty()) return std::nullopt;
      return parse_double(tok);
    }
    const int n = ply_size(t);
    if (pos_ + static_cast<std::size_t>(n) > body_.size()) return std::nullopt;
    unsigned char raw[8];
    std::memcpy(raw, body_.data() + pos_, static_cast<std::size_t>(n));
    pos_ += static_cast<std::size_t>(n);
    const bool swap = (format_ == 2) != (std::endian::native == std::endian::big);
    if (swap) std::reverse(raw, raw + n);
    switch (t) {
      case PlyType::Int8:
        return static_cast<double>(static_cast<std::int8_t>(raw[0]));
      case PlyType::UInt8:
        return static_cast<double>(raw[0]);
      case PlyType::Int16: {
        std::int16_t v;
        std::memcpy(&v, raw, 2);
        return v;
      }
      case PlyType::UInt16: {
        std::uint16_t v;
        std::memcpy(&v, raw, 2);
        return v;
      }
      case PlyType::Int32: {
        std::int32_t v;
        std::memcpy(&v, raw, 4);
        return v;
      }
      case PlyType::UInt32: {
        std::uint32_t v;
        std::memcpy(&v, raw, 4);
        return v;
      }
      case PlyType::Float32: {
        float v;
        std::memcpy(&v, raw, 4);
        return v;
      }
      case PlyType::Float64: {
        double v;
        std::memcpy(&v, raw, 8);
        return v;
      }
    }
    return std::nullopt;
  }
  Error truncated() const {
    return Error{ErrorCode::Parse, name_ + ": the PLY body ends early or holds a value that is not a number"};
  }
  std::size_t remaining_bytes() const { return body_.size() - (format_ == 0 ? 0 : pos_); }

 private:
  Bytes body_;
  int format_;  // 0 ascii, 1 little endian, 2 big endian
  TextCursor text_;
  std::size_t pos_ = 0;
  const std::string& name_;
};

Result<SoupBuilder> read_ply(Bytes b, ReadMeshResult& r, const std::string& name) {
  const auto text = as_text(b);
  const auto end_header = text.find("end_header");
  if (text.substr(0, 3) != "ply" || end_header == std::string_view::npos)
    return fail(ErrorCode::Parse, name + ": not a PLY file (no ply/end_header)");
  auto body_start = text.find('\n', end_header);
  body_start = body_start == std::string_view::npos ? text.size() : body_start + 1;
  TextCursor header(text.substr(0, end_header));
  int format = -1;
  std::vector<PlyElement> elements;
  while (!header.at_end()) {
    const auto key = header.token_on_line();
    if (key == "format") {
      const auto f = header.token_on_line();
      format = f == "ascii" ? 0 : f == "binary_little_endian" ? 1 : f == "binary_big_endian" ? 2 : -1;
      if (format < 0) return fail(ErrorCode::Parse, fmt::format("{}: unknown PLY format \"{}\"", name, f));
    } else if (key == "element") {
      PlyElement e;
      e.name = std::string(header.token_on_line());
      const auto n = parse_int(header.token_on_line());
      if (!n || *n < 0) return fail(ErrorCode::Parse, name + ": bad PLY element count");
      e.count = static_cast<std::uint64_t>(*n);
      elements.push_back(std::move(e));
    } else if (key == "property") {
      if (elements.empty()) return fail(ErrorCode::Parse, name + ": PLY property before any element");
      PlyProperty p;
      auto t = header.token_on_line();
      if (t == "list") {
        p.is_list = true;
        const auto ct = ply_type(header.token_on_line());
        const auto it = ply_type(header.token_on_line());
        if (!ct || !it) return fail(ErrorCode::Parse, name + ": unknown PLY list property type");
        p.count_type = *ct;
        p.type = *it;
      } else {
        const auto st = ply_type(t);
        if (!st) return fail(ErrorCode::Parse, fmt::format("{}: unknown PLY property type \"{}\"", name, t));
        p.type = *st;
      }
      p.name = std::string(header.token_on_line());
      elements.back().properties.push_back(p);
    }
    header.rest_of_line();
  }
  if (format < 0) return fail(ErrorCode::Parse, name + ": the PLY header has no format line");
  r.format = format == 0 ? MeshFormat::PlyAscii : MeshFormat::PlyBinary;

  PlyReader in(b.subspan(body_start), format, name);
  SoupBuilder sb;
  std::vector<std::uint32_t> poly;
  bool have_vertices = false;
  for (const auto& e : elements) {
    // Every element instance needs at least one byte per property (two for ASCII): refuse
    // counts that cannot fit before allocating anything for them.
    if (!e.properties.empty() && e.count > in.remaining_bytes() / e.properties.size())
      return fail(ErrorCode::Parse,
                  fmt::format("{}: the header declares {} {} elements, more than the file holds", name,
                              e.count, e.name));
    const bool is_vertex = e.name == "vertex";
    const bool is_face = e.name == "face";
    const bool is_strip = e.name == "tristrips";
    int xyz[3] = {-1, -1, -1};
    int index_prop = -1;
    for (int i = 0; i < static_cast<int>(e.properties.size()); ++i) {
      const auto& p = e.properties[static_cast<std::size_t>(i)];
      if (!p.is_list && p.name == "x") xyz[0] = i;
      if (!p.is_list && p.name == "y") xyz[1] = i;
      if (!p.is_list && p.name == "z") xyz[2] = i;
      if (p.is_list && (p.name == "vertex_indices" || p.name == "vertex_index")) index_prop = i;
    }
    if (is_vertex) {
      if (xyz[0] < 0 || xyz[1] < 0 || xyz[2] < 0)
        return fail(ErrorCode::Parse, name + ": the PLY vertex element has no x, y, z properties");
      sb.mesh.vertices.resize(e.count);
      have_vertices = true;
    }
    for (std::uint64_t n = 0; n < e.count; ++n) {
      for (int i = 0; i < static_cast<int>(e.properties.size()); ++i) {
        const auto& p = e.properties[static_cast<std::size_t>(i)];
        if (!p.is_list) {
          const auto v = in.read(p.type);
          if (!v) return tl::unexpected(in.truncated());
          if (is_vertex)
            for (int k = 0; k < 3; ++k)
              if (xyz[k] == i) sb.mesh.vertices[n][k] = *v;
          continue;
        }
        const auto cnt = in.read(p.count_type);
        if (!cnt || *cnt < 0 || *cnt > static_cast<double>(in.remaining_bytes()))
          return tl::unexpected(in.truncated());
        const auto count = static_cast<std::size_t>(*cnt);
        const bool wanted = i == index_prop && (is_face || is_strip);
        poly.clear();
        for (std::size_t k = 0; k < count; ++k) {
          const auto v = in.read(p.type);
          if (!v) return tl::unexpected(in.truncated());
          if (wanted) poly.push_back(*v < 0 ? 0xFFFFFFFFu : static_cast<std::uint32_t>(*v));
        }
        if (!wanted) continue;
        if (!have_vertices) return fail(ErrorCode::Parse, name + ": PLY faces come before the vertices");
        const auto nv = sb.mesh.vertices.size();
        if (is_face) {
          for (auto idx : poly)
            if (idx >= nv)
              return fail(
                  ErrorCode::Parse,
                  fmt::format("{}: a face refers to vertex {} but the file has {} vertices", name, idx, nv));
          if (poly.size() >= 3) sb.add_polygon(poly);
        } else {
          // Triangle strips: -1 restarts; the winding alternates along a strip.
          std::size_t start = 0;
          for (std::size_t k = 0; k <= poly.size(); ++k) {
            if (k < poly.size() && poly[k] != 0xFFFFFFFFu) continue;
            for (std::size_t j = start; j + 2 < k; ++j) {
              const auto a = poly[j], b2 = poly[j + 1], c2 = poly[j + 2];
              if (a >= nv || b2 >= nv || c2 >= nv)
                return fail(ErrorCode::Parse,
                            name + ": a triangle strip refers to a vertex that does not exist");
              if (a == b2 || b2 == c2 || a == c2) continue;  // strip-joining degenerates
              if ((j - start) % 2 == 0)
                sb.mesh.triangles.push_back({a, b2, c2});
              else
                sb.mesh.triangles.push_back({b2, a, c2});
            }
            start = k + 1;
          }
        }
      }
    }
  }
  if (!have_vertices) return fail(ErrorCode::Parse, name + ": the PLY file has no vertex element");
  return sb;
}

std::string lower_ext(const std::filesystem::path& p) {
  auto s = p.extension().string();
  std::transform(s.begin(), s.end(), s.begin(), [](unsigned char c) { return std::tolower(c); });
  return s;
}

}  // namespace

std::string_view to_string(MeshFormat format) {
  switch (format) {
    case MeshFormat::StlAscii:
      return "STL (ASCII)";
    case MeshFormat::StlBinary:
      return "STL (binary)";
    case MeshFormat::Obj:
      return "OBJ";
    case MeshFormat::Off:
      return "OFF";
    case MeshFormat::PlyAscii:
      return "PLY (ASCII)";
    case MeshFormat::PlyBinary:
      return "PLY (binary)";
  }
  return "unknown";
}

Result<std::vector<std::byte>> read_file_bytes(const std::filesystem::path& path, std::size_t max_bytes,
                                               bool* was_gzipped) {
  const std::string name = path.string();
  // stat before opening: opening a FIFO with no writer blocks forever, a folder or device is no mesh.
  if (auto c = check_input_file(path); !c) return tl::unexpected(c.error());
  std::error_code ec;
  std::ifstream in(path, std::ios::binary);
  if (!in) return fail(ErrorCode::FileNotFound, name + ": cannot open the file (permissions?)");
  const auto size = std::filesystem::file_size(path, ec);
  if (ec) return fail(ErrorCode::Io, name + ": cannot read the file size");
  if (size > max_bytes)
    return fail(ErrorCode::Parse, fmt::format("{}: larger than {} bytes", name, max_bytes));
  std::vector<std::byte> bytes(size);
  in.read(reinterpret_cast<char*>(bytes.data()), static_cast<std::streamsize>(size));
  if (static_cast<std::uintmax_t>(in.gcount()) != size)
    return fail(ErrorCode::Io, name + ": reading failed part way");
  const bool gz = is_gzip(bytes);
  if (was_gzipped) *was_gzipped = gz;
  if (gz) return gunzip(bytes, max_bytes, name);
  return bytes;
}

Result<ReadMeshResult> read_mesh_from_memory(std::span<const std::byte> input, const std::string& name,
                                             const ReadMeshParams& params) {
  ReadMeshResult r;
  std::vector<std::byte> inflated;
  Bytes b = input;
  if (is_gzip(b)) {
    auto g = gunzip(b, params.max_bytes, name);
    if (!g) return tl::unexpected(g.error());
    inflated = std::move(*g);
    b = inflated;
    r.gzipped = true;
  }
  if (b.empty()) return fail(ErrorCode::Parse, name + ": empty file");
  const auto text = as_text(b);
  const auto first = std::min(text.find_first_not_of(" \t\r\n"), text.size());
  const auto head = text.substr(first, 6);
  Result<SoupBuilder> soup = fail(ErrorCode::Internal, "no reader chosen");
  if (text.substr(0, 3) == "ply") {
    soup = read_ply(b, r, name);
  } else if (head.find("OFF") != std::string_view::npos && head.find("OFF") <= 3) {
    r.format = MeshFormat::Off;
    soup = read_off(b, name);
  } else if (looks_like_ascii_stl(b)) {
    r.format = MeshFormat::StlAscii;
    soup = read_stl_ascii(b, name);
  } else if (b.size() >= 84 && (b.size() - 84) % 50 == 0) {
    soup = read_stl_binary(b, r, name);
  } else if (text.substr(first, 2) == "v " || text.substr(first, 1) == "#" ||
             text.find("\nv ") != std::string_view::npos) {
    // OBJ has no magic number: recognise it by its vertex statements.
    r.format = MeshFormat::Obj;
    soup = read_obj(b, name);
  } else if (b.size() >= 84) {
    soup = read_stl_binary(b, r, name);
  } else {
    return fail(ErrorCode::Parse, name + ": not a mesh file this reader knows (STL, OBJ, OFF, PLY)");
  }
  if (!soup) return tl::unexpected(soup.error());
  const bool is_stl = r.format == MeshFormat::StlAscii || r.format == MeshFormat::StlBinary;
  if (auto f = finish(*soup, r, name, params); !f) return tl::unexpected(f.error());
  // STL stores every facet's corners separately: weld on exact coordinates.
  if (is_stl) weld_exact(r.mesh);
  return r;
}

Result<ReadMeshResult> read_mesh(const std::filesystem::path& path, const ReadMeshParams& params) {
  bool gz = false;
  auto bytes = read_file_bytes(path, params.max_bytes, &gz);
  if (!bytes) return tl::unexpected(bytes.error());
  auto r = read_mesh_from_memory(*bytes, path.string(), params);
  if (r) r->gzipped = gz;
  return r;
}

namespace {

template <class T>
void put(std::ostream& out, T v) {
  if constexpr (std::endian::native == std::endian::big) {
    auto raw = std::bit_cast<std::array<char, sizeof(T)>>(v);
    std::reverse(raw.begin(), raw.end());
    out.write(raw.data(), sizeof(T));
  } else {
    out.write(reinterpret_cast<const char*>(&v), sizeof(T));
  }
}

void write_stl(std::ostream& out, const Mesh& m) {
  char header[80] = {};
  std::snprintf(header, sizeof header, "binary STL written by moldcell");
  out.write(header, 80);
  put<std::uint32_t>(out, static_cast<std::uint32_t>(m.triangles.size()));
  for (const auto& t : m.triangles) {
    const Vec3 n = normalized(triangle_normal(m, t));
    for (int k = 0; k < 3; ++k) put<float>(out, static_cast<float>(n[k]));
    for (auto i : t)
      for (int k = 0; k < 3; ++k) put<float>(out, static_cast<float>(m.vertices[i][k]));
    put<std::uint16_t>(out, 0);
  }
}

void write_obj(std::ostream& out, const Mesh& m) {
  out << "# written by moldcell\n";
  for (const auto& v : m.vertices) out << fmt::format("v {:.9g} {:.9g} {:.9g}\n", v.x, v.y, v.z);
  for (const auto& t : m.triangles) out << fmt::format("f {} {} {}\n", t[0] + 1, t[1] + 1, t[2] + 1);
}

void write_ply(std::ostream& out, const Mesh& m) {
  out << "ply\nformat binary_little_endian 1.0\ncomment written by moldcell\n"
      << "element vertex " << m.vertices.size()
      << "\nproperty double x\nproperty double y\nproperty double z\n"
      << "element face " << m.triangles.size() << "\nproperty list uchar uint vertex_indices\nend_header\n";
  for (const auto& v : m.vertices)
    for (int k = 0; k < 3; ++k) put<double>(out, v[k]);
  for (const auto& t : m.triangles) {
    put<std::uint8_t>(out, 3);
    for (auto i : t) put<std::uint32_t>(out, i);
  }
}

}  // namespace

Result<void> write_mesh(const Mesh& mesh, const std::filesystem::path& path) {
  const auto ext = lower_ext(path);
  if (ext != ".stl" && ext != ".obj" && ext != ".ply")
    return fail(ErrorCode::InvalidArgument,
                path.string() + ": unknown output format; use a .stl, .obj or .ply file name");
  std::ostringstream out(std::ios::binary);
  if (ext == ".stl")
    write_stl(out, mesh);
  else if (ext == ".obj")
    write_obj(out, mesh);
  else
    write_ply(out, mesh);
  return write_file_atomic(path, out.view());
}

}  // namespace moldcell::core
