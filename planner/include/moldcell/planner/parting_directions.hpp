#pragma once
// Parting directions (paper §4.1): k directions sampled uniformly on the sphere (Fibonacci);
// for each, the area of M visible from infinity along it (ray casting from sample faces against
// an AABB tree); the pair (d1, d2) that minimises the area visible from neither.

#include <moldcell/core/config.hpp>
#include <moldcell/core/error.hpp>
#include <moldcell/core/math.hpp>
#include <moldcell/core/mesh.hpp>
#include <moldcell/core/progress.hpp>

namespace moldcell::planner {

struct PartingDirectionParams {
  /// Number of candidate directions k on the sphere. Range [6, 4096], default 128.
  int direction_samples = 128;
  /// Number of faces sampled for visibility (every n-th face when M has more). Range
  /// [100, 10000000], default 8000.
  int visibility_samples = 8000;
  /// Angular tolerance, degrees: a face counts as visible along d when it is visible along some
  /// direction within this cone (grazing faces and speckle do not count as hidden). Range
  /// [0, 15], default 2.
  double angular_tolerance_deg = 2.0;
  /// Smallest angle between d1 and d2, degrees (two-piece molds open in different directions).
  /// Range [0, 180], default 90.
  double min_pair_angle_deg = 90.0;
};
void describe(PartingDirectionParams& p, core::FieldVisitor& v);

struct PartingDirections {
  core::Vec3 d1, d2;                 ///< unit
  double hidden_fraction_d1 = 0;     ///< area of M not visible along d1 / area of M
  double hidden_fraction_d2 = 0;
  double hidden_fraction_pair = 0;   ///< visible along neither
  int directions_tested = 0;
};

/// Errors: Cancelled, InvalidMesh (no area).
core::Result<PartingDirections> parting_directions(const core::Mesh& object, const PartingDirectionParams& params,
                                                   core::Progress& progress);

}  // namespace moldcell::planner
