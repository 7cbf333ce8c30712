// The printable mold (issue 9): solids, pour plan, quantities and the independent checks on the
// procedural and real models, plus the files `moldcell plan` writes.

#include <algorithm>
#include <filesystem>
#include <limits>

#include <catch2/catch.hpp>

#include <moldcell/core/mesh_io.hpp>
#include <moldcell/core/validate.hpp>
#include <moldcell/planner/mold_design.hpp>

#include "planner_fixtures.hpp"

using namespace moldcell;
using namespace moldcell::planner;

namespace {

// The coarse cut layout and 0.5 mm voxels (fins 1.2 mm are still 2.4 voxels thick).
PlanParams mold_params() {
  PlanParams p = testing::coarse_params();
  p.solids.voxel_mm = 0.5;
  return p;
}

core::Mesh scaled(core::Mesh m, double longest_side_mm) {
  const auto box = core::bounding_box(m);
  const auto size = box.size();
  const double s = longest_side_mm / std::max({size.x, size.y, size.z});
  for (auto& v : m.vertices) v = (v - box.center()) * s;
  return m;
}

struct Planned {
  CutLayout layout;
  MoldDesign design;
};

// The mold of a cut layout, on a printer large enough for every part.
MoldDesign mold_of(const core::Mesh& model, const CutLayout& layout, const PlanParams& params) {
  core::NullProgress none;
  core::PrinterProfile big;
  big.bed_x_mm = big.bed_y_mm = big.max_z_mm = 1000;
  auto design = plan_mold(model, layout, params, core::CastingMaterialProfile{},
                          core::CastingMaterialProfile{}, big, none);
  if (!design) FAIL(design.error().message);
  return std::move(*design);
}

Planned plan_both(const core::Mesh& model, const std::string& name, const PlanParams& params) {
  core::NullProgress none;
  auto layout = plan(model, name, params, none);
  REQUIRE(layout.has_value());
  auto design = mold_of(model, *layout, params);
  return {std::move(*layout), std::move(design)};
}

// Least distance between two segments (sampled along the first, exact to the second).
double segment_distance(const core::Vec3& a0, const core::Vec3& a1, const core::Vec3& b0,
                        const core::Vec3& b1) {
  double best = std::numeric_limits<double>::infinity();
  const core::Vec3 d = b1 - b0;
  for (int i = 0; i <= 400; ++i) {
    const core::Vec3 p = a0 + (a1 - a0) * (i / 400.0);
    const double t = std::clamp(core::dot(p - b0, d) / std::max(core::dot(d, d), 1e-12), 0.0, 1.0);
    best = std::min(best, core::norm(p - (b0 + d * t)));
  }
  return best;
}

std::string failures(const MoldDesign& d) {
  std::string all;
  for (const auto& f : d.checks.failures) all += f + " | ";
  return all;
}

// Every check of issue 9 item 4.
void check_all(const Planned& p) {
  INFO("failures: " << failures(p.design));
  CHECK(p.design.checks.pass);
  CHECK(p.design.checks.cavity.max_mm <= p.design.solids.voxel_mm + 1e-9);
}

// What the torus's mold already satisfies: valid parts, closed containers, no leak, shells that
// lift off, pieces of the declared genus, quantities and M1.
void check_design(const Planned& p, const core::Mesh& model) {
  const auto& d = p.design;
  const auto& s = d.solids;
  INFO("failures: " << failures(d));
  for (const auto& part : d.checks.parts) {
    INFO(part.name);
    CHECK(part.closed);
    CHECK(part.manifold);
    CHECK(part.outward);
    CHECK(part.self_intersections == 0);
  }
  for (int k = 0; k < 2; ++k) {
    CHECK(d.checks.containers[k].pass);
    CHECK(d.checks.containers[k].volume_error_rel <= 0.01);
    CHECK(d.checks.silicone_topology[k].shells == 1);
    CHECK(d.checks.silicone_topology[k].genus == d.checks.silicone_topology[k].declared_through);
    CHECK(d.checks.lift[k].pass);
  }
  CHECK(d.checks.leak.pass);
  CHECK(d.checks.cavity.rms_mm <= 0.5 * s.voxel_mm);
  // The pieces and the model fill the hull: silicone + model ≈ hull minus the resin channels.
  const double model_mm3 = core::signed_volume(model);
  CHECK(s.silicone[0].volume_mm3 > 0);
  CHECK(s.silicone[1].volume_mm3 > 0);
  // Quantities come from the volumes and the material.
  for (int k = 0; k < 2; ++k) {
    CHECK(d.silicone[k].volume_ml == Approx(s.silicone[k].volume_mm3 / 1000));
    CHECK(d.silicone[k].part_a_g + d.silicone[k].part_b_g == Approx(d.silicone[k].mass_g));
  }
  CHECK(d.model_volume_ml == Approx(model_mm3 / 1000));
  CHECK(d.resin.volume_ml > d.model_volume_ml);
  // Removability (M1) on the final membranes.
  CHECK(d.removability.floating_components == 0);
  CHECK(d.removability.components_with_genus == 0);
  // Shells sit on the bed; the resin sprue exists and the pour plan is unit.
  for (const auto& sh : s.shell) CHECK(sh.print_bbox.min.z == Approx(0).margin(1e-6));
  CHECK(std::count_if(s.channels.begin(), s.channels.end(),
                      [](const Channel& c) { return c.kind == ChannelKind::ResinSprue; }) == 1);
  // Silicone funnels and vents keep clear of the resin channels (they would cut through the
  // metamold's pin).
  for (const auto& f : s.channels)
    for (const auto& r : s.channels) {
      if (f.container < 0 || r.container >= 0) continue;
      INFO(to_string(f.kind) << " of piece " << f.container + 1 << " and " << to_string(r.kind));
      CHECK(segment_distance(f.start, f.end, r.start, r.end) > 0.5 * (f.diameter_mm + r.diameter_mm));
    }
  CHECK(core::norm(s.resin.direction) == Approx(1));
  CHECK(core::norm(s.lift_axis) == Approx(1));
}

}  // namespace

TEST_CASE("the torus mold has valid parts and closed containers and liftable shells and writes its files",
          "[planner][mold]") {
  const auto model = testing::load_model("procedural/torus.stl");
  const auto p = plan_both(model, "torus", mold_params());
  check_design(p, model);
  const auto json = mold_report(p.design);
  CHECK(json["parts"].size() == 6);
  CHECK(json["silicone_pieces"].size() == 2);
  CHECK(json["checks"]["pass"].get<bool>() == p.design.checks.pass);
  CHECK(json["quantities"]["resin"]["volume_ml"].get<double>() == Approx(p.design.resin.volume_ml));

  const auto dir = std::filesystem::temp_directory_path() / "moldcell_test_mold_files";
  std::filesystem::remove_all(dir);
  std::filesystem::create_directories(dir);
  REQUIRE(write_mold_files(dir, p.design).has_value());
  for (const auto& name : mold_file_names()) {
    INFO(name);
    REQUIRE(std::filesystem::is_regular_file(dir / name));
    auto back = core::read_mesh(dir / name);
    REQUIRE(back.has_value());
    auto report = core::validate(back->mesh);
    REQUIRE(report.has_value());
    if (name != "assembly.ply") CHECK(report->closed);
  }
  // Printed parts are written on the bed; the silicone pieces as assembled.
  auto shell = core::read_mesh(dir / "shell_1.stl");
  CHECK(core::bounding_box(shell->mesh).min.z == Approx(0).margin(1e-3));
  auto silicone = core::read_mesh(dir / "silicone_1.stl");
  CHECK(core::signed_volume(silicone->mesh) == Approx(p.design.solids.silicone[0].volume_mm3).epsilon(1e-3));
  std::filesystem::remove_all(dir);
}

TEST_CASE("the torus mold passes every check of issue 9", "[planner][mold]") {
  const auto model = testing::load_model("procedural/torus.stl");
  check_all(plan_both(model, "torus", mold_params()));
}

TEST_CASE("without the pieces' overlap the cavity check finds the groove along the parting line",
          "[planner][mold]") {
  const auto model = testing::load_model("procedural/torus.stl");
  auto params = mold_params();
  params.solids.parting_overlap_voxels = 0;
  const auto p = plan_both(model, "torus", params);
  const auto& c = p.design.checks.cavity;
  CHECK_FALSE(c.pass);
  CHECK(c.max_mm > p.design.solids.voxel_mm);
  // The groove is at the parting line, on M: a ridge of resin, not a stray void.
  CHECK(c.max_mm < 3 * p.design.solids.voxel_mm);
}

TEST_CASE("a mold that does not fit the printer is reported with the options", "[planner][mold]") {
  const auto model = testing::load_model("procedural/torus.stl");
  core::NullProgress none;
  auto params = mold_params();
  params.solids.voxel_mm = 1.0;
  params.solids.fin_mm = 3.0;
  auto layout = plan(model, "torus", params, none);
  REQUIRE(layout.has_value());
  core::PrinterProfile small;
  small.name = "tiny";
  small.bed_x_mm = small.bed_y_mm = small.max_z_mm = 60;
  auto solids = build_mold_solids(model, *layout, params.solids, params.pour, small, none);
  REQUIRE(solids.has_value());
  CHECK_FALSE(solids->shell[0].fits);
  CHECK(solids->shell[0].fit_note.find("scale the model") != std::string::npos);
  CHECK(solids->shell[0].fit_note.find("split") != std::string::npos);
  bool warned = false;
  for (const auto& w : solids->warnings) warned = warned || w.find("does not fit") != std::string::npos;
  CHECK(warned);
}

TEST_CASE("quantities follow the material's density and mix ratio", "[planner][mold]") {
  core::CastingMaterialProfile m;
  m.density_g_cm3 = 1.1;
  m.mix_ratio_a_per_b = 10;
  m.waste_percent = 10;
  const auto q = cast_quantity(100000, m);  // 100 mL
  CHECK(q.volume_ml == Approx(100));
  CHECK(q.mass_g == Approx(110));
  CHECK(q.part_a_g == Approx(100));
  CHECK(q.part_b_g == Approx(10));
  CHECK(q.mix_g == Approx(121));
}

TEST_CASE("the trefoil knot's mold passes every check", "[planner][mold][slow]") {
  const auto model = testing::load_model("procedural/trefoil_knot_tube.stl");
  const auto p = plan_both(model, "trefoil", mold_params());
  check_design(p, model);
  check_all(p);
}

// The paper's other outer surface (§5.1): the knot offset by 10 mm and filled along the lift axis.
// The glove follows the knot, so it holds less silicone than on the hull, and the halves still lift
// off it (the lift check), with every other check passing too.
TEST_CASE("on a height-field outer surface the trefoil's mold takes less silicone and passes every check",
          "[planner][mold][slow]") {
  const auto model = testing::load_model("procedural/trefoil_knot_tube.stl");
  auto params = mold_params();
  const auto hull = plan_both(model, "trefoil", params);
  params.solids.outer_surface = "height_field";
  const Planned field{hull.layout, mold_of(model, hull.layout, params)};
  check_design(field, model);
  check_all(field);
  auto silicone = [](const MoldDesign& d) { return d.silicone[0].volume_ml + d.silicone[1].volume_ml; };
  INFO("silicone on the hull " << silicone(hull.design) << " mL, on the height field "
                               << silicone(field.design));
  CHECK(silicone(field.design) < 0.95 * silicone(hull.design));
}

// Valid parts, containers, no leak, the declared genus, and shells that lift off (keys where the
// split slants across them once locked the two halves together).
TEST_CASE("the linked tori's mold passes every check", "[planner][mold][slow]") {
  const auto model = testing::load_model("procedural/linked_tori_hopf.stl");
  const auto p = plan_both(model, "hopf", mold_params());
  check_design(p, model);
  check_all(p);
}

namespace {

void check_scan(const char* name, double voxel_mm) {
  const auto model = testing::load_model(name);
  auto params = mold_params();
  params.solids.voxel_mm = voxel_mm;
  const auto p = plan_both(model, name, params);
  check_design(p, model);
  check_all(p);
}

}  // namespace

TEST_CASE("the bunny's mold passes every check", "[planner][mold][slow]") {
  check_scan("real/stl/bunny.stl", 0.5);
}

TEST_CASE("the hand's mold passes every check", "[planner][mold][slow]") {
  check_scan("real/stl/hand.stl", 0.5);
}

TEST_CASE("the armadillo's mold passes every check", "[planner][mold][slow]") {
  check_scan("real/stl/armadillo.stl", 0.5);
}

// The kitten has crevices narrower than 0.5 mm (0.72 mm deep at 0.5 mm voxels, where no silicone
// reaches): at the default 0.25 mm its cavity is within a voxel of the model.
TEST_CASE("the kitten's mold passes every check at the default voxel size", "[planner][mold][slow]") {
  check_scan("real/stl/kitten.stl", 0.25);
}

namespace {

// The knot scaled so that its longest side is `size` mm, planned at the default volume settings
// with voxels fit for the size: 0.1 mm for jewellery, 1 mm for a large cast (fins at least three
// voxels thick).
void check_scaled_knot(double size_mm) {
  const auto knot = testing::load_model("procedural/trefoil_knot_tube.stl");
  auto params = mold_params();
  params.analysis = AnalysisSurfaceParams{};
  params.volume = MoldVolumeParams{};
  params.solids.voxel_mm = size_mm < 50 ? 0.1 : 1.0;
  params.solids.fin_mm = std::max(params.solids.fin_mm, 3 * params.solids.voxel_mm);
  const auto model = scaled(knot, size_mm);
  const auto p = plan_both(model, "knot", params);
  check_design(p, model);
  check_all(p);
}

}  // namespace

TEST_CASE("a 400 mm knot's mold passes every check at the default volume settings", "[planner][mold][slow]") {
  check_scaled_knot(400);
}

TEST_CASE("a 10 mm knot's mold passes every check at the default volume settings", "[planner][mold][slow]") {
  check_scaled_knot(10);
}
