#pragma once
// A small software rasteriser for the project's pictures (README images of the mold assembly, the
// casting sheet): triangle meshes shaded with a key light, a fill light, ambient and a rim light,
// seen through an orthographic camera that fits the scene, with silhouette and crease outlines,
// 3D arrows and round markers drawn on top, written as PNG through libpng.
//
// How it works, and why the pictures have no cracks and do not depend on the thread count:
// vertices are projected to fixed-point sample coordinates (1/256 sample), so the edge functions of
// a triangle are exact 64-bit integers and the edge two triangles share is evaluated to exactly
// opposite values; a fill rule gives each sample on a shared edge to exactly one of them. Each
// sample keeps one 64-bit key, (depth << 32 | face), updated by an atomic minimum, so the nearest
// face wins (the lower face number on a tie) whatever order the threads rasterise in. Shading is
// flat (one colour per triangle), two-sided: a face seen from behind is lit as if it faced the
// camera, so open surfaces (membranes) render as well as closed solids. The image is rendered at
// `supersample`² samples per pixel and box-filtered down (anti-aliasing of edges, arrows, markers).

#include <array>
#include <cstdint>
#include <filesystem>
#include <span>
#include <string>
#include <string_view>
#include <vector>

#include <moldcell/core/error.hpp>
#include <moldcell/core/math.hpp>
#include <moldcell/core/mesh.hpp>
#include <moldcell/core/mesh_io.hpp>

namespace moldcell::core {

class FieldVisitor;

/// An sRGB colour, 8 bits a channel.
using Rgb = std::array<std::uint8_t, 3>;

/// One mesh of the scene. The mesh is not copied; it must outlive the render() call.
struct RenderMesh {
  const Mesh* mesh = nullptr;  ///< the triangles to draw (mm); must not be null
  Rgb colour{200, 200, 205};   ///< base colour of every triangle without a face colour
  /// Per-triangle base colours, one per mesh->triangles entry (overrides `colour`), or empty.
  std::vector<Rgb> face_colours;
};

/// A 3D arrow drawn on top of the meshes (never hidden by them): a shaft with a triangular head
/// whose tip is at `to`. Pour directions and vents on the casting sheet. An arrow seen end-on (its
/// projection shorter than its head is wide) is drawn as a ring with a dot around its tip, whichever
/// way it points.
struct Arrow {
  Vec3 from;                ///< tail, mm (scene coordinates)
  Vec3 to;                  ///< tip, mm
  Rgb colour{220, 40, 40};  ///< fill colour; a 1 px darker outline is drawn around it
  double width_px = 4;      ///< shaft width in output pixels, (0, 200]; the head is 3.5 times as wide
  /// Head length in output pixels, [0, 1000]; 0 = automatic: 4 shaft widths, at most half the arrow.
  double head_length_px = 0;
};

/// A filled disc drawn on top of everything (vent positions, points of interest).
struct Marker {
  Vec3 at;                  ///< centre, mm (scene coordinates)
  Rgb colour{40, 40, 220};  ///< fill colour; a 1 px darker outline is drawn around it
  double radius_px = 6;     ///< radius in output pixels, (0, 500]
};

struct RenderParams {
  /// Image width, pixels. Range [16, 16384]. Default 1200.
  int width = 1200;
  /// Image height, pixels. Range [16, 16384]. Default 900.
  int height = 900;
  /// Anti-aliasing: samples per pixel along each axis (n² per pixel). Range [1, 4]. Default 2.
  int supersample = 2;
  /// Viewing direction, from the camera towards the scene (any length, not zero). Default
  /// (-0.6, 1, -0.6): from the front (-y), to the right (+x) and above (+z), so +x runs left to
  /// right and the planner's metamolds, placed beside the mold along +x, appear to its right.
  Vec3 view_dir{-0.6, 1.0, -0.6};
  /// The scene direction shown pointing up in the image (projected perpendicular to view_dir;
  /// when parallel to it, +y and then +x is used instead). Default +z.
  Vec3 up{0, 0, 1};
  /// Empty border kept on each side when fitting the scene, as a fraction of the image width
  /// (left, right) and height (top, bottom). Range [0, 0.45]. Default 0.05.
  double margin_rel = 0.05;
  /// Background colour. Default white.
  Rgb background{255, 255, 255};
  /// Darkens silhouettes, occluding edges and the boundaries between parts (different meshes or
  /// different base colours), and (lighter) creases sharper than crease_deg. Default true.
  bool outlines = true;
  /// Dihedral angle between the normals of two adjacent visible faces above which their common
  /// edge is drawn as a crease, degrees. Range [1, 180]; 180 draws no creases. Default 40.
  double crease_deg = 40;
  /// The box (mm) the camera fits instead of the scene, so that several pictures share one framing
  /// (the casting sheet's steps). Empty (the default) fits every finite vertex of the meshes and
  /// the arrows' and markers' points. Not a config field: set by the caller only. Triangles with
  /// a vertex more than about 2 million samples outside the image are dropped.
  BBox fit_box{};
};
void describe(RenderParams& p, FieldVisitor& v);

/// Checks every field of `p` against its range, and that the sample buffer
/// (width·height·supersample², 8 bytes a sample) stays under 2^27 samples.
/// Errors: InvalidArgument naming the field.
[[nodiscard]] Result<void> check_params(const RenderParams& p);

/// The orthographic camera of a rendered image: where a scene point lands in it. The casting
/// sheet places its labels next to arrows with this.
struct ViewTransform {
  Vec3 right, up, forward;    ///< unit camera axes in scene coordinates (forward = view_dir)
  double centre_right = 0;    ///< dot(p, right) of the scene point at the image centre, mm
  double centre_up = 0;       ///< dot(p, up) of the scene point at the image centre, mm
  double px_per_mm = 1;       ///< output pixels per mm
  int width = 0, height = 0;  ///< output pixels

  /// Output-pixel position of `p`: x from the left edge, y from the top edge, pixel centres at .5.
  Vec2 to_pixel(const Vec3& p) const;
};

/// An 8-bit RGB image, rows from the top, 3 bytes a pixel.
struct Image {
  int width = 0, height = 0;
  std::vector<std::uint8_t> rgb;  ///< width·height·3 bytes
  ViewTransform view;             ///< the camera that produced it (identity-like for decoded images)

  Rgb at(int x, int y) const {
    const auto* p = &rgb[(static_cast<std::size_t>(y) * width + x) * 3];
    return {p[0], p[1], p[2]};
  }
};

/// Renders the meshes, then the arrows, then the markers, with the camera fitted to the scene (or
/// to params.fit_box). Triangles with a non-finite vertex or zero projected area are skipped; an
/// empty scene gives an image of the background colour. Runs in parallel (TBB) over triangles and
/// image rows; the result does not depend on the thread count.
/// Errors: InvalidArgument (params out of range, a null mesh, face_colours not matching the
/// triangles, a vertex index out of range, an arrow or marker size out of range or a non-finite
/// arrow or marker point, more than 2^32 - 2 triangles).
[[nodiscard]] Result<Image> render(std::span<const RenderMesh> meshes, std::span<const Arrow> arrows,
                                   std::span<const Marker> markers, const RenderParams& params = {});

/// The image as PNG bytes (8-bit RGB, libpng's default compression).
/// Errors: InvalidArgument (size not matching the pixels), Internal (libpng failed).
[[nodiscard]] Result<std::string> encode_png(const Image& image);
/// Encodes and writes through write_file_atomic. Errors: those of encode_png, Io.
[[nodiscard]] Result<void> write_png(const Image& image, const std::filesystem::path& path);

/// A mesh with the per-face colours its file carried.
struct ColouredMesh {
  Mesh mesh;
  /// One colour per triangle, or empty when the file has none (then draw it in a default colour).
  std::vector<Rgb> face_colours;
  std::vector<std::string> warnings;  ///< defects tolerated while reading, one sentence each
};

/// Reads a mesh file with its colours. PLY (ASCII or binary, either endianness, optionally gzip)
/// with a `vertex` element holding x, y, z and a `face` element holding one index list
/// (vertex_indices or vertex_index) is read here, keeping face colours (red, green, blue; integer
/// 0-255 or float 0-1) or, lacking those, the average of vertex colours; polygons are fanned into
/// triangles, each keeping the polygon's colour; triangles on a non-finite vertex are dropped with a
/// warning. This covers the planner's assembly.ply and cut_layout.ply. Every other file (STL, OBJ,
/// OFF, other PLY layouts) goes through read_mesh and comes back without colours.
/// Errors: FileNotFound, Io, Parse (truncated, an index out of range), InvalidMesh (no triangles).
[[nodiscard]] Result<ColouredMesh> read_coloured_mesh(const std::filesystem::path& path,
                                                      const ReadMeshParams& params = {});

}  // namespace moldcell::core
