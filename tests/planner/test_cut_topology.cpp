// The Betti-number metric itself (cut_topology.hpp), on volumes whose answer is known.

#include <catch2/catch.hpp>

#include "coarse_volume.hpp"
#include "cut_topology_impl.hpp"

using namespace moldcell;
using namespace moldcell::planner;
using moldcell::planner::testing::coarse_volume;
using moldcell::planner::testing::plane_cut;
using moldcell::planner::testing::Volume;

namespace {

CutComplex topology(const Volume& v, const std::vector<std::uint8_t>& cut) {
  return cut_complex(v.mold.volume, v.mold.tet_neighbors, v.graph, v.tet_edges, cut, v.mold.object_face_shell,
                     v.mold.object_shells);
}

}  // namespace

TEST_CASE("the uncut mold volume around a torus has one handle and one void", "[planner][topology]") {
  const auto& v = coarse_volume("procedural/torus.stl");
  const auto c = topology(v, std::vector<std::uint8_t>(v.graph.edges.size(), 0));
  REQUIRE(c.topology.pieces.size() == 1);
  CHECK(c.topology.pieces[0].b1 == 1);
  CHECK(c.topology.pieces[0].b2 == 1);  // the torus' inside is enclosed by the volume
  CHECK(c.topology.pieces[0].touches_hull);
  CHECK_FALSE(c.topology.all_balls());
}

TEST_CASE("cutting the torus volume along its equator plane leaves two balls", "[planner][topology]") {
  const auto& v = coarse_volume("procedural/torus.stl");
  const auto mesh = testing::load_model("procedural/torus.stl");
  const auto c = topology(v, plane_cut(v, core::bounding_box(mesh).center().z));
  REQUIRE(c.topology.pieces.size() == 2);
  for (const auto& p : c.topology.pieces) {
    CHECK(p.b1 == 0);
    CHECK(p.b2 == 0);
    CHECK(p.touches_hull);
  }
  CHECK(c.topology.all_balls());
  // Point labels agree with the piece sizes.
  std::vector<std::size_t> count(2, 0);
  for (auto piece : c.point_piece) ++count[piece];
  CHECK(count[0] == c.topology.pieces[0].vertices);
  CHECK(count[1] == c.topology.pieces[1].vertices);
}

TEST_CASE("two linked tori: two handles uncut, one per half after a plane cut", "[planner][topology]") {
  const auto& v = coarse_volume("procedural/linked_tori_hopf.stl");
  CHECK(v.mold.object_shells == 2);
  const auto uncut = topology(v, std::vector<std::uint8_t>(v.graph.edges.size(), 0));
  REQUIRE(uncut.topology.pieces.size() == 1);
  CHECK(uncut.topology.pieces[0].b1 == 2);
  CHECK(uncut.topology.pieces[0].b2 == 2);
  // The plane through the centre cuts one ring across and leaves an arch over each half.
  const auto mesh = testing::load_model("procedural/linked_tori_hopf.stl");
  const auto cut = topology(v, plane_cut(v, core::bounding_box(mesh).center().z));
  REQUIRE(cut.topology.pieces.size() == 2);
  CHECK(cut.topology.pieces[0].b1 == 1);
  CHECK(cut.topology.pieces[1].b1 == 1);
  CHECK(cut.topology.pieces_with_handles == 2);
}

TEST_CASE("a piece cut off from the hull is reported as floating", "[planner][topology]") {
  const auto& v = coarse_volume("procedural/torus.stl");
  // Cut every edge touching the hull: the whole volume is one piece that no longer reaches ∂H,
  // and each hull point becomes a piece of its own... except that hull points stay joined along
  // hull edges, so the hull shell is one more piece.
  std::vector<std::uint8_t> cut(v.graph.edges.size(), 0);
  const auto& kind = v.mold.volume.point_kind;
  for (std::size_t e = 0; e < cut.size(); ++e) {
    const bool a = kind[v.graph.edges[e][0]] == static_cast<std::uint8_t>(PointKind::Hull);
    const bool b = kind[v.graph.edges[e][1]] == static_cast<std::uint8_t>(PointKind::Hull);
    cut[e] = a != b;
  }
  const auto c = topology(v, cut);
  REQUIRE(c.topology.pieces.size() == 2);
  CHECK(c.topology.pieces_off_shell == 1);
  CHECK_FALSE(c.topology.all_balls());
}
