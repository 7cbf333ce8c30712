// The rasteriser: PNG output decodes to the requested size, the scene is framed and shaded, colours,
// arrows and markers land where they should, degenerate input renders, and coloured PLY reads back.

#include <catch2/catch.hpp>

#include <cmath>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <functional>
#include <map>
#include <numbers>
#include <random>
#include <set>

#include <fmt/format.h>
#include <png.h>
#include <unistd.h>

#include <moldcell/core/config.hpp>
#include <moldcell/core/mesh_io.hpp>
#include <moldcell/core/render.hpp>

#include "test_util.hpp"

using namespace moldcell;
using core::Rgb;

namespace {

// Decodes PNG bytes with libpng directly, independent of the encoder under test.
core::Image decode(const std::string& bytes) {
  png_image png{};
  png.version = PNG_IMAGE_VERSION;
  REQUIRE(png_image_begin_read_from_memory(&png, bytes.data(), bytes.size()));
  png.format = PNG_FORMAT_RGB;
  core::Image img;
  img.width = int(png.width);
  img.height = int(png.height);
  img.rgb.resize(PNG_IMAGE_SIZE(png));
  REQUIRE(png_image_finish_read(&png, nullptr, img.rgb.data(), 0, nullptr));
  return img;
}

core::Image render_ok(std::span<const core::RenderMesh> meshes, std::span<const core::Arrow> arrows,
                      std::span<const core::Marker> markers, const core::RenderParams& p) {
  auto r = core::render(meshes, arrows, markers, p);
  INFO((r ? std::string() : r.error().message));
  REQUIRE(r);
  return std::move(*r);
}

bool is(const Rgb& a, const Rgb& b) {
  return a == b;
}

core::Mesh icosphere(int subdivisions, double radius, core::Vec3 centre = {}) {
  const double t = (1 + std::sqrt(5.0)) / 2;
  core::Mesh m;
  for (core::Vec3 v : {core::Vec3{-1, t, 0},
                       {1, t, 0},
                       {-1, -t, 0},
                       {1, -t, 0},
                       {0, -1, t},
                       {0, 1, t},
                       {0, -1, -t},
                       {0, 1, -t},
                       {t, 0, -1},
                       {t, 0, 1},
                       {-t, 0, -1},
                       {-t, 0, 1}})
    m.vertices.push_back(core::normalized(v));
  m.triangles = {{0, 11, 5},  {0, 5, 1},  {0, 1, 7},  {0, 7, 10}, {0, 10, 11}, {1, 5, 9}, {5, 11, 4},
                 {11, 10, 2}, {10, 7, 6}, {7, 1, 8},  {3, 9, 4},  {3, 4, 2},   {3, 2, 6}, {3, 6, 8},
                 {3, 8, 9},   {4, 9, 5},  {2, 4, 11}, {6, 2, 10}, {8, 6, 7},   {9, 8, 1}};
  for (int s = 0; s < subdivisions; ++s) {
    std::vector<core::Triangle> next;
    std::map<std::pair<std::uint32_t, std::uint32_t>, std::uint32_t> mid;
    auto midpoint = [&](std::uint32_t a, std::uint32_t b) {
      const auto key = std::minmax(a, b);
      auto [it, fresh] = mid.try_emplace({key.first, key.second}, std::uint32_t(m.vertices.size()));
      if (fresh) m.vertices.push_back(core::normalized(m.vertices[a] + m.vertices[b]));
      return it->second;
    };
    for (const auto& f : m.triangles) {
      const auto ab = midpoint(f[0], f[1]), bc = midpoint(f[1], f[2]), ca = midpoint(f[2], f[0]);
      next.push_back({f[0], ab, ca});
      next.push_back({f[1], bc, ab});
      next.push_back({f[2], ca, bc});
      next.push_back({ab, bc, ca});
    }
    m.triangles = std::move(next);
  }
  for (auto& v : m.vertices) v = centre + v * radius;
  return m;
}

std::size_t count_if_pixels(const core::Image& img, auto pred) {
  std::size_t n = 0;
  for (int y = 0; y < img.height; ++y)
    for (int x = 0; x < img.width; ++x) n += pred(img.at(x, y));
  return n;
}

std::filesystem::path temp_dir(const std::string& name) {
  auto d =
      std::filesystem::temp_directory_path() / ("moldcell_render_" + name + "_" + std::to_string(::getpid()));
  std::filesystem::remove_all(d);
  std::filesystem::create_directories(d);
  return d;
}

}  // namespace

TEST_CASE("a rendered cube encodes to a PNG of the requested size, framed on a white background",
          "[core][render]") {
  const auto cube = test::cube(10);
  const core::RenderMesh m{&cube, {200, 200, 200}, {}};
  core::RenderParams p;
  p.width = 320;
  p.height = 240;
  const auto img = render_ok({&m, 1}, {}, {}, p);
  auto png = core::encode_png(img);
  REQUIRE(png);
  REQUIRE(png->substr(0, 8) == std::string("\x89PNG\r\n\x1a\n", 8));
  const auto back = decode(*png);
  REQUIRE(back.width == 320);
  REQUIRE(back.height == 240);
  REQUIRE(back.rgb == img.rgb);
  const Rgb white{255, 255, 255};
  for (auto [x, y] : {std::pair{0, 0}, {319, 0}, {0, 239}, {319, 239}}) CHECK(is(back.at(x, y), white));
  // The cube's centre projects to the image centre, and the object fills the height to the margin.
  const auto c = img.view.to_pixel({5, 5, 5});
  CHECK(c.x == Approx(160).margin(1e-6));
  CHECK(c.y == Approx(120).margin(1e-6));
  CHECK_FALSE(is(back.at(160, 120), white));
  int top = 240, bottom = -1, left = 320, right = -1;
  for (int y = 0; y < 240; ++y)
    for (int x = 0; x < 320; ++x)
      if (!is(back.at(x, y), white))
        top = std::min(top, y), bottom = std::max(bottom, y), left = std::min(left, x),
        right = std::max(right, x);
  // Fit: the limiting dimension spans (1 - 2 · 0.05) of the image, within a pixel of anti-aliasing.
  const bool height_limited = (bottom - top) > (right - left) * 240.0 / 320.0;
  if (height_limited) {
    CHECK(bottom - top + 1 == Approx(0.9 * 240).margin(2));
  } else {
    CHECK(right - left + 1 == Approx(0.9 * 320).margin(2));
  }
  CHECK(top >= 10);
  CHECK(left >= 14);
  CHECK(bottom <= 229);
  CHECK(right <= 305);
}

TEST_CASE("the three visible faces of a cube are shaded differently", "[core][render]") {
  const auto cube = test::cube(10);
  const core::RenderMesh m{&cube, {200, 200, 200}, {}};
  core::RenderParams p;
  p.width = p.height = 200;
  p.outlines = false;
  const auto img = render_ok({&m, 1}, {}, {}, p);
  // The centres of the top (+z), front (-y) and right (+x) faces, seen from the default view.
  const auto top = img.view.to_pixel({5, 5, 10}), front = img.view.to_pixel({5, 0, 5}),
             side = img.view.to_pixel({10, 5, 5});
  const Rgb a = img.at(int(top.x), int(top.y)), b = img.at(int(front.x), int(front.y)),
            c = img.at(int(side.x), int(side.y));
  CHECK(a != b);
  CHECK(b != c);
  CHECK(a != c);
  // Grey in, grey out: shading scales all channels alike.
  for (const Rgb& g : {a, b, c}) {
    CHECK(g[0] == g[1]);
    CHECK(g[1] == g[2]);
    CHECK(g[0] < 255);
  }
}

TEST_CASE("a shaded sphere shows many grey levels and a darkened silhouette", "[core][render]") {
  const auto sphere = icosphere(4, 20);
  const core::RenderMesh m{&sphere, {180, 180, 180}, {}};
  core::RenderParams p;
  p.width = p.height = 300;
  const auto img = render_ok({&m, 1}, {}, {}, p);
  std::set<int> levels;
  std::size_t object = 0;
  for (int y = 0; y < 300; ++y)
    for (int x = 0; x < 300; ++x) {
      const Rgb c = img.at(x, y);
      if (c == Rgb{255, 255, 255}) continue;
      ++object;
      levels.insert(c[0]);
    }
  CHECK(levels.size() >= 40);
  // A disc of diameter 0.9 · 300 px.
  CHECK(double(object) == Approx(std::numbers::pi * 135 * 135).epsilon(0.03));
  // The outline: just inside the left silhouette the pixels are darker than any lit pixel nearby.
  const auto centre = img.view.to_pixel({0, 0, 0});
  const int y = int(centre.y);
  int x = 0;
  while (img.at(x, y) == Rgb{255, 255, 255}) ++x;
  int darkest_rim = 255;
  for (int k = 0; k < 2; ++k) darkest_rim = std::min<int>(darkest_rim, img.at(x + k, y)[0]);
  CHECK(darkest_rim < int(img.at(x + 6, y)[0]) - 30);
}

TEST_CASE("face colours override the mesh colour", "[core][render]") {
  const auto cube = test::cube(10);
  core::RenderMesh m{&cube, {30, 30, 220}, std::vector<Rgb>(cube.triangles.size(), Rgb{220, 30, 30})};
  core::RenderParams p;
  p.width = p.height = 200;
  const auto img = render_ok({&m, 1}, {}, {}, p);
  const auto red = count_if_pixels(img, [](Rgb c) { return c[0] > c[1] + 80 && c[0] > c[2] + 80; });
  const auto blue = count_if_pixels(img, [](Rgb c) { return c[2] > c[0] + 40; });
  CHECK(red > 200 * 200 / 4);
  CHECK(blue == 0);
  // Half the faces blue: both colours show.
  for (std::size_t t = 0; t < 6; ++t) m.face_colours[t] = {30, 30, 220};
  const auto mixed = render_ok({&m, 1}, {}, {}, p);
  CHECK(count_if_pixels(mixed, [](Rgb c) { return c[2] > c[0] + 80; }) > 1000);
  CHECK(count_if_pixels(mixed, [](Rgb c) { return c[0] > c[2] + 80; }) > 1000);
}

TEST_CASE("arrows and markers are drawn on top of the meshes", "[core][render]") {
  const auto cube = test::cube(10);
  const core::RenderMesh m{&cube, {200, 200, 200}, {}};
  // An arrow from inside the cube (hidden in 3D) out through its top: drawn on top regardless.
  const core::Arrow arrow{{5, 5, 5}, {5, 5, 25}, {20, 200, 20}, 6, 0};
  const core::Marker marker{{0, 0, 10}, {240, 160, 0}, 8};
  core::RenderParams p;
  p.width = p.height = 300;
  const auto img = render_ok({&m, 1}, {&arrow, 1}, {&marker, 1}, p);
  auto green = [](Rgb c) { return c[1] > c[0] + 80 && c[1] > c[2] + 80; };
  const auto mid = img.view.to_pixel({5, 5, 10});  // inside the cube, on the shaft
  CHECK(green(img.at(int(mid.x), int(mid.y))));
  const auto tail = img.view.to_pixel({5, 5, 6});
  CHECK(green(img.at(int(tail.x), int(tail.y))));
  // Near the tip, within the head.
  const auto head = img.view.to_pixel({5, 5, 24});
  CHECK(green(img.at(int(head.x), int(head.y) + 2)));
  CHECK(count_if_pixels(img, green) > 6 * 40);
  // The frame includes the arrow: its tip is inside the image.
  const auto tip = img.view.to_pixel({5, 5, 25});
  CHECK(tip.y >= 0.05 * 300 - 1);
  const auto mc = img.view.to_pixel(marker.at);
  CHECK(img.at(int(mc.x), int(mc.y)) == marker.colour);
  CHECK(img.at(int(mc.x) + 3, int(mc.y) - 3) == marker.colour);
  // Without the overlays those pixels are the cube's grey.
  const auto plain = render_ok({&m, 1}, {}, {}, p);
  CHECK(count_if_pixels(plain, green) == 0);
}

TEST_CASE("an arrow along the view direction is drawn as a ring", "[core][render]") {
  core::RenderParams p;
  p.width = p.height = 100;
  p.view_dir = {0, 0, -1};
  p.up = {0, 1, 0};
  const core::Arrow arrow{{0, 0, 10}, {0, 0, 0}, {200, 0, 0}, 4, 0};
  const core::Marker corner{{30, 30, 0}, {0, 0, 200}, 2};  // gives the frame a size
  const auto img = render_ok({}, {&arrow, 1}, {&corner, 1}, p);
  CHECK(count_if_pixels(img, [](Rgb c) { return c[0] > 150 && c[1] < 60; }) > 20);
}

TEST_CASE("an empty scene is all background", "[core][render]") {
  core::RenderParams p;
  p.width = 64;
  p.height = 48;
  p.background = {10, 20, 30};
  const auto img = render_ok({}, {}, {}, p);
  REQUIRE(img.rgb.size() == 64 * 48 * 3);
  CHECK(count_if_pixels(img, [](Rgb c) { return c == Rgb{10, 20, 30}; }) == 64 * 48);
  // A mesh with no triangles, too.
  const core::Mesh empty;
  const core::RenderMesh m{&empty, {0, 0, 0}, {}};
  const auto img2 = render_ok({&m, 1}, {}, {}, p);
  CHECK(img2.rgb == img.rgb);
}

TEST_CASE("degenerate triangles and non-finite vertices render without harm", "[core][render]") {
  const auto clean = test::cube(10);
  auto cube = clean;
  const auto n = std::uint32_t(cube.vertices.size());
  cube.vertices.push_back({std::nan(""), 0, 0});
  cube.vertices.push_back({std::numeric_limits<double>::infinity(), 0, 0});
  cube.triangles.push_back({0, 0, 0});      // a point
  cube.triangles.push_back({0, 1, 1});      // a segment
  cube.triangles.push_back({0, 4, 0});      // a segment again
  cube.triangles.push_back({n, 1, 2});      // NaN
  cube.triangles.push_back({n + 1, 1, 2});  // infinity
  const core::RenderMesh m{&cube, {200, 200, 200}, {}}, cm{&clean, {200, 200, 200}, {}};
  core::RenderParams p;
  p.width = p.height = 100;
  // The extra triangles are skipped and the non-finite vertices do not enter the frame.
  CHECK(render_ok({&m, 1}, {}, {}, p).rgb == render_ok({&cm, 1}, {}, {}, p).rgb);
  // A finite vertex far out (1e300 mm, 1e308 mm) enters the frame: the cube shrinks to nothing, the
  // picture stays valid.
  for (double far : {1e300, 1e308}) {
    auto big = clean;
    big.vertices.push_back({far, far, -far});
    big.triangles.push_back({0, 1, 8});
    const core::RenderMesh bm{&big, {200, 200, 200}, {}};
    const auto img = render_ok({&bm, 1}, {}, {}, p);
    CHECK(img.rgb.size() == 100 * 100 * 3);
    CHECK(std::isfinite(img.view.px_per_mm));
  }
}

TEST_CASE("bad input is refused with InvalidArgument", "[core][render]") {
  auto cube = test::cube(10);
  core::RenderParams p;
  p.width = p.height = 64;
  const core::RenderMesh null_mesh{nullptr, {}, {}};
  CHECK(core::render({&null_mesh, 1}, {}, {}, p).error().code == core::ErrorCode::InvalidArgument);
  const core::RenderMesh few_colours{&cube, {}, std::vector<Rgb>(3)};
  CHECK(core::render({&few_colours, 1}, {}, {}, p).error().code == core::ErrorCode::InvalidArgument);
  cube.triangles.push_back({0, 1, 99});
  const core::RenderMesh out_of_range{&cube, {}, {}};
  CHECK(core::render({&out_of_range, 1}, {}, {}, p).error().code == core::ErrorCode::InvalidArgument);
  const core::Arrow bad_arrow{{0, 0, 0}, {std::nan(""), 0, 0}, {}, 4, 0};
  CHECK(core::render({}, {&bad_arrow, 1}, {}, p).error().code == core::ErrorCode::InvalidArgument);
  const core::Marker bad_marker{{0, 0, 0}, {}, 0};
  CHECK(core::render({}, {}, {&bad_marker, 1}, p).error().code == core::ErrorCode::InvalidArgument);
  for (auto change : std::vector<std::function<void(core::RenderParams&)>>{
           [](auto& q) { q.width = 8; }, [](auto& q) { q.height = 20000; },
           [](auto& q) { q.supersample = 0; },
           [](auto& q) {
             q.view_dir = {0, 0, 0};
           },
           [](auto& q) {
             q.up = {std::nan(""), 0, 1};
           },
           [](auto& q) { q.margin_rel = 0.5; }, [](auto& q) { q.crease_deg = 0; },
           [](auto& q) { q.width = q.height = 16384, q.supersample = 4; }}) {
    core::RenderParams q;
    change(q);
    auto r = core::render({}, {}, {}, q);
    REQUIRE_FALSE(r);
    CHECK(r.error().code == core::ErrorCode::InvalidArgument);
  }
}

TEST_CASE("two triangles sharing an edge leave no crack and draw nothing twice", "[core][render]") {
  // A square seen straight on, split along a diagonal, and a disc fanned into 500 slivers.
  core::Mesh square;
  square.vertices = {{0, 0, 0}, {10, 0, 0}, {10, 10, 0}, {0, 10, 0}};
  square.triangles = {{0, 1, 2}, {0, 2, 3}};
  core::Mesh disc;
  disc.vertices.push_back({25, 5, 0});
  for (int k = 0; k < 500; ++k) {
    const double a = 2 * std::numbers::pi * k / 500;
    disc.vertices.push_back({25 + 5 * std::cos(a), 5 + 5 * std::sin(a), 0});
  }
  for (std::uint32_t k = 0; k < 500; ++k) disc.triangles.push_back({0, 1 + k, 1 + (k + 1) % 500});
  const core::RenderMesh a{&square, {100, 100, 100}, {}}, b{&disc, {100, 100, 100}, {}};
  const std::array meshes{a, b};
  core::RenderParams p;
  p.width = 330;
  p.height = 110;
  p.view_dir = {0, 0, -1};
  p.up = {0, 1, 0};
  p.outlines = false;
  p.supersample = 1;
  const auto img = render_ok(meshes, {}, {}, p);
  const Rgb bg{255, 255, 255};
  // Every pixel strictly inside the square and the disc is covered.
  std::size_t holes = 0;
  for (int y = 0; y < img.height; ++y)
    for (int x = 0; x < img.width; ++x) {
      const double u = (x + 0.5 - img.view.to_pixel({0, 0, 0}).x) / img.view.px_per_mm;
      const double v = (img.view.to_pixel({0, 0, 0}).y - (y + 0.5)) / img.view.px_per_mm;
      const double margin = 1.5 / img.view.px_per_mm;
      const bool in_square = u > margin && u < 10 - margin && v > margin && v < 10 - margin;
      const bool in_disc = std::hypot(u - 25, v - 5) < 5 - margin;
      if ((in_square || in_disc) && img.at(x, y) == bg) ++holes;
    }
  CHECK(holes == 0);
  // Flat-on faces all share one shade.
  const auto s = img.view.to_pixel({5, 5, 0}), d = img.view.to_pixel({25, 5, 0});
  CHECK(img.at(int(s.x), int(s.y)) == img.at(int(d.x), int(d.y)));
}

TEST_CASE("rendering is deterministic", "[core][render]") {
  const auto sphere = icosphere(3, 10);
  const auto cube = test::cube(12, {-6, -6, -6});
  const core::RenderMesh a{&sphere, {200, 120, 80}, {}}, b{&cube, {120, 160, 220}, {}};
  const std::array meshes{a, b};
  core::RenderParams p;
  p.width = 240;
  p.height = 180;
  const auto first = render_ok(meshes, {}, {}, p);
  for (int k = 0; k < 3; ++k) CHECK(render_ok(meshes, {}, {}, p).rgb == first.rgb);
}

TEST_CASE("PNG encoding round-trips and write_png writes a file", "[core][render]") {
  core::Image img;
  img.width = 37;
  img.height = 23;
  img.rgb.resize(37 * 23 * 3);
  std::mt19937 rng(7);
  for (auto& b : img.rgb) b = std::uint8_t(rng());
  auto png = core::encode_png(img);
  REQUIRE(png);
  const auto back = decode(*png);
  CHECK(back.width == 37);
  CHECK(back.height == 23);
  CHECK(back.rgb == img.rgb);

  const auto dir = temp_dir("png");
  REQUIRE(core::write_png(img, dir / "a.png"));
  std::ifstream in(dir / "a.png", std::ios::binary);
  const std::string file((std::istreambuf_iterator<char>(in)), {});
  CHECK(file == *png);
  const auto missing = core::write_png(img, dir / "no" / "such" / "a.png");
  REQUIRE_FALSE(missing);
  CHECK(missing.error().code == core::ErrorCode::Io);
  img.rgb.pop_back();
  CHECK(core::encode_png(img).error().code == core::ErrorCode::InvalidArgument);
  std::filesystem::remove_all(dir);
}

namespace {

// The planner's assembly.ply layout: binary little endian, float x y z, uchar/int index lists, rgb.
std::string assembly_ply(const core::Mesh& m, const std::vector<Rgb>& colours) {
  std::string out = fmt::format(
      "ply\nformat binary_little_endian 1.0\ncomment test\nelement vertex {}\nproperty float x\n"
      "property float y\nproperty float z\nelement face {}\nproperty list uchar int vertex_indices\n"
      "property uchar red\nproperty uchar green\nproperty uchar blue\nend_header\n",
      m.vertices.size(), m.triangles.size());
  auto put = [&](auto v) {
    char b[sizeof v];
    std::memcpy(b, &v, sizeof v);
    out.append(b, sizeof v);
  };
  for (const auto& v : m.vertices) put(float(v.x)), put(float(v.y)), put(float(v.z));
  for (std::size_t t = 0; t < m.triangles.size(); ++t) {
    put(std::uint8_t{3});
    for (auto i : m.triangles[t]) put(std::int32_t(i));
    for (auto c : colours[t]) put(c);
  }
  return out;
}

void write_bytes(const std::filesystem::path& p, const std::string& bytes) {
  std::ofstream out(p, std::ios::binary);
  out << bytes;
}

}  // namespace

TEST_CASE("coloured PLY files read back with their face colours", "[core][render]") {
  const auto dir = temp_dir("ply");
  const auto cube = test::cube(10);
  std::vector<Rgb> colours(12);
  for (std::size_t t = 0; t < 12; ++t) colours[t] = {std::uint8_t(20 * t), std::uint8_t(255 - 10 * t), 7};
  write_bytes(dir / "assembly.ply", assembly_ply(cube, colours));
  auto r = core::read_coloured_mesh(dir / "assembly.ply");
  REQUIRE(r);
  CHECK(r->mesh.triangles.size() == 12);
  CHECK(r->mesh.vertices.size() == 8);
  CHECK(r->face_colours == colours);
  CHECK(core::signed_volume(r->mesh) == Approx(1000));

  SECTION("it renders in its colours") {
    for (auto& c : colours) c = {230, 20, 20};
    write_bytes(dir / "red.ply", assembly_ply(cube, colours));
    auto red = core::read_coloured_mesh(dir / "red.ply");
    REQUIRE(red);
    const core::RenderMesh m{&red->mesh, {0, 0, 255}, red->face_colours};
    core::RenderParams p;
    p.width = p.height = 100;
    const auto img = render_ok({&m, 1}, {}, {}, p);
    CHECK(count_if_pixels(img, [](Rgb c) { return c[0] > c[1] + 100; }) > 100 * 100 / 4);
  }
  SECTION("ASCII PLY with quads and vertex colours") {
    write_bytes(
        dir / "quad.ply",
        "ply\nformat ascii 1.0\nelement vertex 4\nproperty double x\nproperty double y\nproperty double z\n"
        "property uchar red\nproperty uchar green\nproperty uchar blue\nelement face 1\n"
        "property list uchar uint vertex_index\nend_header\n0 0 0 255 0 0\n1 0 0 255 0 0\n1 1 0 0 0 255\n"
        "0 1 0 0 0 255\n4 0 1 2 3\n");
    auto q = core::read_coloured_mesh(dir / "quad.ply");
    REQUIRE(q);
    REQUIRE(q->mesh.triangles.size() == 2);
    REQUIRE(q->face_colours.size() == 2);
    CHECK(q->face_colours[0] == Rgb{170, 0, 85});  // corners 0, 1, 2
    CHECK(q->face_colours[1] == Rgb{85, 0, 170});  // corners 0, 2, 3
  }
  SECTION("files without colours go through read_mesh") {
    REQUIRE(core::write_mesh(cube, dir / "cube.stl"));
    auto s = core::read_coloured_mesh(dir / "cube.stl");
    REQUIRE(s);
    CHECK(s->mesh.triangles.size() == 12);
    CHECK(s->face_colours.empty());
  }
  SECTION("a truncated or inconsistent file is a Parse error naming it") {
    auto bytes = assembly_ply(cube, colours);
    write_bytes(dir / "cut.ply", bytes.substr(0, bytes.size() - 5));
    auto cut = core::read_coloured_mesh(dir / "cut.ply");
    REQUIRE_FALSE(cut);
    CHECK(cut.error().code == core::ErrorCode::Parse);
    CHECK(cut.error().message.find("cut.ply") != std::string::npos);
    auto bad = cube;
    bad.triangles[3][1] = 8;
    write_bytes(dir / "bad.ply", assembly_ply(bad, colours));
    auto b = core::read_coloured_mesh(dir / "bad.ply");
    REQUIRE_FALSE(b);
    CHECK(b.error().code == core::ErrorCode::Parse);
    // A count larger than the file could hold is refused before allocating.
    auto huge = bytes;
    huge.replace(huge.find("element face 12"), 15, "element face 999999999");
    write_bytes(dir / "huge.ply", huge);
    CHECK(core::read_coloured_mesh(dir / "huge.ply").error().code == core::ErrorCode::Parse);
  }
  SECTION("triangles on non-finite vertices are dropped with their colours") {
    auto m = cube;
    m.vertices.push_back({std::nan(""), 0, 0});
    m.triangles.push_back({0, 1, 8});
    auto cs = colours;
    cs.push_back({1, 2, 3});
    write_bytes(dir / "nan.ply", assembly_ply(m, cs));
    auto n = core::read_coloured_mesh(dir / "nan.ply");
    REQUIRE(n);
    CHECK(n->mesh.triangles.size() == 12);
    CHECK(n->face_colours == colours);
    CHECK(n->warnings.size() == 1);
  }
  std::filesystem::remove_all(dir);
}

TEST_CASE("render settings read from JSON with defaults, bounds and unknown keys", "[core][render]") {
  auto p = core::read_config<core::RenderParams>(
      nlohmann::json::parse(
          R"({"width": 640, "view_dir": [0, 0, -1], "background": {"g": 0}, "outlines": false})"),
      "render.json");
  REQUIRE(p);
  CHECK(p->width == 640);
  CHECK(p->height == 900);
  CHECK(p->view_dir == core::Vec3{0, 0, -1});
  CHECK(p->background == Rgb{255, 0, 255});
  CHECK_FALSE(p->outlines);
  CHECK(core::check_params(*p));
  // A view_dir of two numbers passes the reader but not the check.
  auto two =
      core::read_config<core::RenderParams>(nlohmann::json::parse(R"({"view_dir": [0, 1]})"), "r.json");
  REQUIRE(two);
  CHECK_FALSE(core::check_params(*two));
  auto bad = core::read_config<core::RenderParams>(
      nlohmann::json::parse(R"({"width": 5, "colour": 1, "background": {"r": 300}})"), "r.json");
  REQUIRE_FALSE(bad);
  CHECK(bad.error().message.find("width") != std::string::npos);
  CHECK(bad.error().message.find("colour") != std::string::npos);
  CHECK(bad.error().message.find("background.r") != std::string::npos);
  // The resolved settings write back and read again to the same values.
  const auto j = core::to_json(*p);
  auto again = core::read_config<core::RenderParams>(j, "resolved");
  REQUIRE(again);
  CHECK(again->view_dir == p->view_dir);
  CHECK(again->background == p->background);
  CHECK(again->width == p->width);
}

TEST_CASE("a shared fit_box gives pictures one framing", "[core][render]") {
  const auto small = test::cube(5), big = test::cube(10);
  const core::RenderMesh a{&small, {200, 200, 200}, {}}, b{&big, {200, 200, 200}, {}};
  core::RenderParams p;
  p.width = p.height = 200;
  p.fit_box = core::bounding_box(big);
  const auto ia = render_ok({&a, 1}, {}, {}, p), ib = render_ok({&b, 1}, {}, {}, p);
  CHECK(ia.view.px_per_mm == ib.view.px_per_mm);
  CHECK(ia.view.to_pixel({1, 2, 3}).x == ib.view.to_pixel({1, 2, 3}).x);
  const auto covered = [](const core::Image& img) {
    return count_if_pixels(img, [](Rgb c) { return c != Rgb{255, 255, 255}; });
  };
  // Half the size, a quarter of the area.
  CHECK(double(covered(ia)) == Approx(covered(ib) / 4.0).epsilon(0.05));
  // Overlays far outside the frame are clipped, not a crash.
  const core::Arrow far_arrow{{-1e12, 0, 0}, {1e12, 1e9, 0}, {0, 200, 0}, 4, 0};
  const core::Marker far_marker{{1e15, 1e15, 0}, {0, 0, 200}, 10};
  const auto ic = render_ok({&a, 1}, {&far_arrow, 1}, {&far_marker, 1}, p);
  CHECK(ic.view.px_per_mm == ia.view.px_per_mm);
}
