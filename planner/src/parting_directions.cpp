#include <moldcell/planner/parting_directions.hpp>

#include <atomic>
#include <bit>
#include <cmath>
#include <numbers>

#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>

#include "surface_index.hpp"

namespace moldcell::planner {

void describe(PartingDirectionParams& p, core::FieldVisitor& v) {
  v.field("direction_samples", p.direction_samples, {.min = 6, .max = 4096});
  v.field("visibility_samples", p.visibility_samples, {.min = 100, .max = 10000000});
  v.field("angular_tolerance_deg", p.angular_tolerance_deg, {.min = 0, .max = 15});
  v.field("min_pair_angle_deg", p.min_pair_angle_deg, {.min = 0, .max = 180});
}

namespace {
using core::Vec3;

Vec3 any_perpendicular(const Vec3& d) {
  const Vec3 a = std::abs(d.x) < 0.9 ? Vec3{1, 0, 0} : Vec3{0, 1, 0};
  return core::normalized(core::cross(d, a));
}
}  // namespace

core::Result<PartingDirections> parting_directions(const core::Mesh& object, const PartingDirectionParams& params,
                                                   core::Progress& progress) {
  const SurfaceIndex index(object);
  const double diag = core::bounding_box(object).diagonal();
  const auto nf = object.triangles.size();
  const std::size_t stride = std::max<std::size_t>(1, (nf + params.visibility_samples - 1) / params.visibility_samples);
  struct Sample {
    Vec3 origin, normal;
    double area;
  };
  std::vector<Sample> samples;
  double total_area = 0;
  for (std::size_t f = 0; f < nf; f += stride) {
    const auto& t = object.triangles[f];
    const Vec3 n = core::triangle_normal(object, t);
    const double a = core::norm(n) * 0.5;
    if (!(a > 0)) continue;
    const Vec3 c = (object.vertices[t[0]] + object.vertices[t[1]] + object.vertices[t[2]]) / 3.0;
    const Vec3 u = n / (2 * a);
    samples.push_back({c + u * (1e-5 * diag), u, a});
    total_area += a;
  }
  if (samples.empty() || !(total_area > 0))
    return core::fail(core::ErrorCode::InvalidMesh, "the surface has no area to find parting directions on");

  const int k = params.direction_samples;
  std::vector<Vec3> dirs(k);
  const double golden = std::numbers::pi * (3.0 - std::sqrt(5.0));
  for (int i = 0; i < k; ++i) {
    const double z = 1.0 - (2.0 * i + 1.0) / k, r = std::sqrt(std::max(0.0, 1.0 - z * z));
    dirs[i] = {r * std::cos(golden * i), r * std::sin(golden * i), z};
  }
  const std::size_t words = (samples.size() + 63) / 64;
  std::vector<std::uint64_t> visible(static_cast<std::size_t>(k) * words, 0);
  const double tol = params.angular_tolerance_deg * std::numbers::pi / 180.0;
  const double facing = -std::sin(tol);
  std::atomic<int> finished{0};
  std::atomic<bool> cancelled{false};
  tbb::parallel_for(tbb::blocked_range<int>(0, k, 1), [&](const auto& r) {
    for (int i = r.begin(); i != r.end(); ++i) {
      if (cancelled || progress.cancelled()) {
        cancelled = true;
        return;
      }
      const Vec3 d = dirs[i];
      const Vec3 e1 = any_perpendicular(d), e2 = core::cross(d, e1);
      const double s = std::tan(tol);
      const Vec3 cone[4] = {core::normalized(d + e1 * s), core::normalized(d - e1 * s), core::normalized(d + e2 * s),
                            core::normalized(d - e2 * s)};
      auto* bits = &visible[static_cast<std::size_t>(i) * words];
      for (std::size_t f = 0; f < samples.size(); ++f) {
        const auto& smp = samples[f];
        if (core::dot(smp.normal, d) < facing) continue;
        bool seen = !index.ray_hits(smp.origin, d);
        for (int c = 0; !seen && tol > 0 && c < 4; ++c)
          seen = core::dot(smp.normal, cone[c]) >= 0 && !index.ray_hits(smp.origin, cone[c]);
        if (seen) bits[f / 64] |= std::uint64_t{1} << (f % 64);
      }
      progress.update("parting directions", 0.9 * (++finished) / k);
    }
  });
  if (cancelled) return core::fail(core::ErrorCode::Cancelled, "planning cancelled");

  auto hidden_area = [&](const std::uint64_t* a, const std::uint64_t* b) {
    double h = 0;
    for (std::size_t w = 0; w < words; ++w) {
      std::uint64_t hidden = ~(a[w] | (b ? b[w] : 0));
      if (w + 1 == words && samples.size() % 64) hidden &= (std::uint64_t{1} << (samples.size() % 64)) - 1;
      while (hidden) {
        const int bit = std::countr_zero(hidden);
        h += samples[w * 64 + bit].area;
        hidden &= hidden - 1;
      }
    }
    return h / total_area;
  };
  const double min_cos = std::cos(params.min_pair_angle_deg * std::numbers::pi / 180.0);
  PartingDirections best;
  double best_hidden = std::numeric_limits<double>::infinity();
  for (int i = 0; i < k; ++i)
    for (int j = i + 1; j < k; ++j) {
      if (core::dot(dirs[i], dirs[j]) > min_cos + 1e-12) continue;
      const double h = hidden_area(&visible[i * words], &visible[j * words]);
      // Ties (common on symmetric parts) go to the pair closest to opposite.
      if (h < best_hidden - 1e-12 ||
          (h < best_hidden + 1e-12 && core::dot(dirs[i], dirs[j]) < core::dot(best.d1, best.d2))) {
        best_hidden = h;
        best.d1 = dirs[i];
        best.d2 = dirs[j];
        best.hidden_fraction_d1 = hidden_area(&visible[i * words], nullptr);
        best.hidden_fraction_d2 = hidden_area(&visible[j * words], nullptr);
      }
    }
  if (!std::isfinite(best_hidden))
    return core::fail(core::ErrorCode::InvalidArgument, "no direction pair is at least min_pair_angle_deg apart");
  best.hidden_fraction_pair = best_hidden;
  best.directions_tested = k;
  progress.update("parting directions", 1.0);
  return best;
}

}  // namespace moldcell::planner
