#pragma once
// Parting directions (paper §4.1): k directions sampled uniformly on the sphere (Fibonacci);
// for each, the area of M visible from infinity along it (ray casting from sample faces against
// an AABB tree); the pair (d1, d2) that minimises the area visible from neither. The grid's best
// pair is then refined locally: the grid's spacing (about 18° at k = 128) leaves a symmetric
// part's axis up to ~7° away from every grid direction.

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
  /// Refine the grid's best pair: a pattern search on the sphere that turns the pair as a whole,
  /// or moves d1 or d2 alone, by a step halved from half the grid spacing down to
  /// refine_min_step_deg, keeping min_pair_angle_deg. It minimises the same hidden area; among
  /// pairs hiding the same area (the objective is constant between sample faces, and flat around
  /// a symmetric part's axis) it takes the one that sees M more head-on (facing_fraction_pair),
  /// which peaks on the axis of a symmetric part. It costs one to two times the grid search
  /// (100–260 directions evaluated, against the grid's 128). Default true.
  bool refine = true;
  /// Smallest step of the refinement, degrees. Range [0.01, 10], default 0.25.
  double refine_min_step_deg = 0.25;
};
void describe(PartingDirectionParams& p, core::FieldVisitor& v);

struct PartingDirections {
  core::Vec3 d1, d2;              ///< unit
  double hidden_fraction_d1 = 0;  ///< area of M not visible along d1 / area of M
  double hidden_fraction_d2 = 0;
  double hidden_fraction_pair = 0;  ///< visible along neither
  /// How head-on the pair sees M (the refinement's tie-break): Σ over the sample faces of area ×
  /// the larger cosine between the face normal and d1 or d2, counting a direction only where it
  /// sees the face (and a negative cosine as 0), / their total area. In [0, 1].
  double facing_fraction_pair = 0;
  int directions_tested = 0;   ///< grid directions
  int refine_evaluations = 0;  ///< directions evaluated by the refinement
};

/// The k candidate directions the search starts from: a Fibonacci lattice on the unit sphere.
std::vector<core::Vec3> direction_grid(int k);

/// Errors: Cancelled, InvalidMesh (no area), InvalidArgument (no grid pair min_pair_angle_deg apart).
core::Result<PartingDirections> parting_directions(const core::Mesh& object,
                                                   const PartingDirectionParams& params,
                                                   core::Progress& progress);

}  // namespace moldcell::planner
