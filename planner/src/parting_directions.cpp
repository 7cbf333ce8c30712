#include <moldcell/planner/parting_directions.hpp>

#include <algorithm>
#include <atomic>
#include <bit>
#include <cmath>
#include <limits>
#include <numbers>
#include <vector>

#include <fmt/format.h>

#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>

#include "surface_index.hpp"

namespace moldcell::planner {

std::vector<core::Vec3> direction_grid(int k) {
  std::vector<core::Vec3> dirs(k);
  const double golden = std::numbers::pi * (3.0 - std::sqrt(5.0));
  for (int i = 0; i < k; ++i) {
    const double z = 1.0 - (2.0 * i + 1.0) / k, r = std::sqrt(std::max(0.0, 1.0 - z * z));
    dirs[i] = {r * std::cos(golden * i), r * std::sin(golden * i), z};
  }
  return dirs;
}

namespace {

// The widest angle between two grid directions, degrees: the largest min_pair_angle_deg the grid
// search can satisfy (152.6° at k = 6, 179.6° at k = 128).
double widest_grid_pair_deg(int k) {
  const auto dirs = direction_grid(k);
  double least = 1;
  for (int i = 0; i < k; ++i)
    for (int j = i + 1; j < k; ++j) least = std::min(least, core::dot(dirs[i], dirs[j]));
  return std::acos(std::clamp(least, -1.0, 1.0)) * 180 / std::numbers::pi;
}

}  // namespace

void describe(PartingDirectionParams& p, core::FieldVisitor& v) {
  v.field("direction_samples", p.direction_samples, {.min = 6, .max = 4096});
  v.field("visibility_samples", p.visibility_samples, {.min = 100, .max = 10000000});
  v.field("angular_tolerance_deg", p.angular_tolerance_deg, {.min = 0, .max = 15});
  v.field("min_pair_angle_deg", p.min_pair_angle_deg, {.min = 0, .max = 180});
  v.field("refine", p.refine);
  v.field("refine_min_step_deg", p.refine_min_step_deg, {.min = 0.01, .max = 10});
  // Every grid of at least 6 directions has a pair 150° apart; wider minimums depend on the grid.
  if (p.min_pair_angle_deg > 150) {
    const double widest = widest_grid_pair_deg(p.direction_samples);
    v.check(p.min_pair_angle_deg <= widest, "min_pair_angle_deg",
            fmt::format("= {} is out of range: expected at most {:.2f}, the widest pair of the {} directions "
                        "of \"direction_samples\"",
                        p.min_pair_angle_deg, std::floor(widest * 100) / 100, p.direction_samples));
  }
}

namespace {
using core::Vec3;

constexpr double kDeg = std::numbers::pi / 180.0;

Vec3 any_perpendicular(const Vec3& d) {
  const Vec3 a = std::abs(d.x) < 0.9 ? Vec3{1, 0, 0} : Vec3{0, 1, 0};
  return core::normalized(core::cross(d, a));
}

struct Sample {
  Vec3 origin, normal;
  double area;
};

// Visibility of the sample faces from infinity along directions: a face is visible along d when
// it faces d within the angular tolerance and the ray to d, or one of four rays on the
// tolerance cone around d that it faces, leaves M.
class Visibility {
 public:
  Visibility(const SurfaceIndex& index, const std::vector<Sample>& samples, double tolerance_deg)
      : index_(index), samples_(samples), tol_(tolerance_deg * kDeg) {}

  std::size_t words() const { return (samples_.size() + 63) / 64; }

  // Bits of samples [64 w0, 64 w1) into `bits` (indexed from word 0), and where `facing` is
  // given, area × max(0, cos) of the visible ones (0 for the hidden).
  void run(const Vec3& d, std::size_t w0, std::size_t w1, std::uint64_t* bits, double* facing) const {
    const Vec3 e1 = any_perpendicular(d), e2 = core::cross(d, e1);
    const double s = std::tan(tol_);
    const Vec3 cone[4] = {core::normalized(d + e1 * s), core::normalized(d - e1 * s),
                          core::normalized(d + e2 * s), core::normalized(d - e2 * s)};
    const double least = -std::sin(tol_);
    const std::size_t end = std::min(samples_.size(), 64 * w1);
    for (std::size_t f = 64 * w0; f < end; ++f) {
      const auto& smp = samples_[f];
      const double c = core::dot(smp.normal, d);
      if (facing) facing[f] = 0;
      if (c < least) continue;
      bool seen = !index_.ray_hits(smp.origin, d);
      for (int k = 0; !seen && tol_ > 0 && k < 4; ++k)
        seen = core::dot(smp.normal, cone[k]) >= 0 && !index_.ray_hits(smp.origin, cone[k]);
      if (!seen) continue;
      bits[f / 64] |= std::uint64_t{1} << (f % 64);
      if (facing) facing[f] = smp.area * std::max(0.0, c);
    }
  }

 private:
  const SurfaceIndex& index_;
  const std::vector<Sample>& samples_;
  double tol_;
};

// One direction of the refinement, evaluated over all samples (parallel over words).
struct Evaluated {
  Vec3 d;
  std::vector<std::uint64_t> bits;
  std::vector<double> facing;
};

Evaluated evaluate(const Visibility& vis, std::size_t sample_count, const Vec3& d) {
  Evaluated e{d, std::vector<std::uint64_t>(vis.words(), 0), std::vector<double>(sample_count, 0.0)};
  tbb::parallel_for(tbb::blocked_range<std::size_t>(0, vis.words(), 4),
                    [&](const auto& r) { vis.run(d, r.begin(), r.end(), e.bits.data(), e.facing.data()); });
  return e;
}

// What the refinement compares: the hidden area first, then how head-on the pair sees M.
struct Score {
  double hidden = std::numeric_limits<double>::infinity();
  double facing = 0;
  bool better_than(const Score& o) const {
    if (hidden < o.hidden - 1e-12) return true;
    return hidden < o.hidden + 1e-12 && facing > o.facing + 1e-12;
  }
};

}  // namespace

core::Result<PartingDirections> parting_directions(const core::Mesh& object,
                                                   const PartingDirectionParams& params,
                                                   core::Progress& progress) {
  const SurfaceIndex index(object);
  const double diag = core::bounding_box(object).diagonal();
  const auto nf = object.triangles.size();
  const std::size_t stride =
      std::max<std::size_t>(1, (nf + params.visibility_samples - 1) / params.visibility_samples);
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
  const std::vector<Vec3> dirs = direction_grid(k);
  const Visibility vis(index, samples, params.angular_tolerance_deg);
  const std::size_t words = vis.words();
  std::vector<std::uint64_t> visible(static_cast<std::size_t>(k) * words, 0);
  const double progress_share = params.refine ? 0.6 : 0.9;
  std::atomic<int> finished{0};
  std::atomic<bool> cancelled{false};
  tbb::parallel_for(tbb::blocked_range<int>(0, k, 1), [&](const auto& r) {
    for (int i = r.begin(); i != r.end(); ++i) {
      if (cancelled || progress.cancelled()) {
        cancelled = true;
        return;
      }
      vis.run(dirs[i], 0, words, &visible[static_cast<std::size_t>(i) * words], nullptr);
      progress.update("parting directions", progress_share * (++finished) / k);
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
  const double min_cos = std::cos(params.min_pair_angle_deg * kDeg);
  PartingDirections best;
  double best_hidden = std::numeric_limits<double>::infinity();
  int best_i = -1, best_j = -1;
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
        best_i = i;
        best_j = j;
      }
    }
  if (!std::isfinite(best_hidden))
    return core::fail(core::ErrorCode::InvalidArgument,
                      "no direction pair is at least min_pair_angle_deg apart");
  best.hidden_fraction_pair = best_hidden;
  best.hidden_fraction_d1 = hidden_area(&visible[best_i * words], nullptr);
  best.hidden_fraction_d2 = hidden_area(&visible[best_j * words], nullptr);
  best.directions_tested = k;

  auto facing_area = [&](const Evaluated& a, const Evaluated& b) {
    double s = 0;
    for (std::size_t f = 0; f < samples.size(); ++f) s += std::max(a.facing[f], b.facing[f]);
    return s / total_area;
  };
  auto score = [&](const Evaluated& a, const Evaluated& b) {
    return Score{hidden_area(a.bits.data(), b.bits.data()), facing_area(a, b)};
  };
  Evaluated e1 = evaluate(vis, samples.size(), best.d1), e2 = evaluate(vis, samples.size(), best.d2);
  Score current = score(e1, e2);
  if (params.refine) {
    // Pattern search. A round tries the pair turned as a whole by the step about two axes
    // perpendicular to d1, both ways (a pair near opposite stays so: moving one direction alone
    // leaves the other's opposite side and loses head-on area, which stalls single moves on a
    // symmetric part), then, if none improves the score, d1 and d2 each moved alone by the step
    // along ± two tangent axes. It keeps the best improving move, and halves the step when none
    // improves. The first step (half the grid spacing) reaches across the grid cell around each
    // direction.
    const double spacing = std::sqrt(4 * std::numbers::pi / k);
    const double min_step = params.refine_min_step_deg * kDeg;
    constexpr int kRoundsPerStep = 12;  // then the step is halved even if it still improves
    const int steps = 1 + static_cast<int>(std::floor(std::log2(std::max(1.0, 0.5 * spacing / min_step))));
    int evaluations = 2;
    auto rotate = [](const Vec3& v, const Vec3& axis, double angle) {  // Rodrigues, `axis` unit
      return v * std::cos(angle) + core::cross(axis, v) * std::sin(angle) +
             axis * (core::dot(axis, v) * (1 - std::cos(angle)));
    };
    double step = 0.5 * spacing;
    for (int level = 0; level < steps; ++level, step *= 0.5) {
      for (int round = 0; round < kRoundsPerStep; ++round) {
        if (progress.cancelled()) return core::fail(core::ErrorCode::Cancelled, "planning cancelled");
        bool moved = false;
        for (int kind = 0; kind < 2 && !moved; ++kind) {
          // Candidate pairs: the new directions and which of d1, d2 they replace.
          struct Candidate {
            Vec3 d1, d2;
            bool new1, new2;
          };
          std::vector<Candidate> candidates;
          const Vec3 t1 = any_perpendicular(e1.d), t2 = core::cross(e1.d, t1);
          if (kind == 0) {
            for (const Vec3& axis : {t1, t2})
              for (const double sign : {1.0, -1.0})
                candidates.push_back({core::normalized(rotate(e1.d, axis, sign * step)),
                                      core::normalized(rotate(e2.d, axis, sign * step)), true, true});
          } else {
            const Vec3 u1 = any_perpendicular(e2.d), u2 = core::cross(e2.d, u1);
            for (const Vec3& t : {t1, t1 * -1.0, t2, t2 * -1.0})
              candidates.push_back(
                  {core::normalized(e1.d * std::cos(step) + t * std::sin(step)), e2.d, true, false});
            for (const Vec3& u : {u1, u1 * -1.0, u2, u2 * -1.0})
              candidates.push_back(
                  {e1.d, core::normalized(e2.d * std::cos(step) + u * std::sin(step)), false, true});
          }
          std::erase_if(candidates,
                        [&](const Candidate& c) { return core::dot(c.d1, c.d2) > min_cos + 1e-12; });
          // The directions to evaluate, two per rotated pair.
          std::vector<Evaluated> fresh(2 * candidates.size());
          tbb::parallel_for(std::size_t{0}, fresh.size(), [&](std::size_t i) {
            const auto& c = candidates[i / 2];
            if (i % 2 == 0 ? c.new1 : c.new2)
              fresh[i] = evaluate(vis, samples.size(), i % 2 == 0 ? c.d1 : c.d2);
          });
          int chosen = -1;
          Score chosen_score = current;
          for (std::size_t c = 0; c < candidates.size(); ++c) {
            evaluations += candidates[c].new1 + candidates[c].new2;
            const Evaluated& a = candidates[c].new1 ? fresh[2 * c] : e1;
            const Evaluated& b = candidates[c].new2 ? fresh[2 * c + 1] : e2;
            const Score sc = score(a, b);
            if (sc.better_than(chosen_score)) chosen = static_cast<int>(c), chosen_score = sc;
          }
          if (chosen < 0) continue;
          if (candidates[chosen].new1) e1 = std::move(fresh[2 * chosen]);
          if (candidates[chosen].new2) e2 = std::move(fresh[2 * chosen + 1]);
          current = chosen_score;
          moved = true;
        }
        if (!moved) break;
      }
      progress.update("parting directions", 0.6 + 0.3 * (level + 1) / steps);
    }
    best.d1 = e1.d;
    best.d2 = e2.d;
    best.hidden_fraction_pair = current.hidden;
    best.hidden_fraction_d1 = hidden_area(e1.bits.data(), nullptr);
    best.hidden_fraction_d2 = hidden_area(e2.bits.data(), nullptr);
    best.refine_evaluations = evaluations;
  }
  best.facing_fraction_pair = current.facing;
  progress.update("parting directions", 1.0);
  return best;
}

}  // namespace moldcell::planner
