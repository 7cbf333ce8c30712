#pragma once
// The casting sheet's pictures, rendered from the plan's meshes with core/render: the parts as
// they sit on the bed, each container exploded and assembled with its pour arrows and vents, the
// silicone pieces coming off their metamolds, the composite mold closing, the resin pour and the
// cast coming out. Meshes are read once and shared by the pictures that show them.
//
// Arrow and marker colours are fixed so that the captions can name them: red = pour here
// (along the arrow), orange = "up" as the container leans by the tilt angle (grey = upright, for
// comparison), green = the way a part moves (assembling, demolding), blue dots = vents, magenta dots = air
// pockets that no vent reaches (drained by the tilt), yellow dots = slits in the silicone.

#include <filesystem>
#include <map>
#include <string>

#include <moldcell/core/error.hpp>
#include <moldcell/core/render.hpp>

#include "sheet_data.hpp"

namespace moldcell::fabrication::sheet {

inline constexpr core::Rgb kPourColour{220, 40, 40};
inline constexpr core::Rgb kTiltColour{245, 150, 20};
inline constexpr core::Rgb kUprightColour{130, 130, 130};
inline constexpr core::Rgb kMoveColour{40, 160, 60};
inline constexpr core::Rgb kVentColour{40, 80, 230};
inline constexpr core::Rgb kTrapColour{210, 40, 200};
inline constexpr core::Rgb kSlitColour{250, 220, 0};

/// One rendered picture of the sheet.
struct Picture {
  std::string file;  ///< file name beside the Markdown ("container_1.png")
  std::string alt;   ///< what it shows, one line
  std::string png;   ///< the encoded PNG bytes
  int width = 0, height = 0;
  double render_s = 0;  ///< time to render and encode, s (mesh reading not included)
};

/// Renders the pictures of one plan. Not thread-safe (the mesh cache).
class PictureMaker {
 public:
  /// `width` in pixels ([200, 4000]; height = 3/4 of it).
  PictureMaker(const SheetData& data, int width);

  /// The printed parts side by side, each as it sits on the bed (print orientation).
  [[nodiscard]] core::Result<Picture> print_parts();
  /// The planner's coloured assembly (assembly.ply), the whole mold at a glance.
  [[nodiscard]] core::Result<Picture> overview();
  /// Metamold `piece` going into shell `piece` (exploded along the lift axis, green arrow).
  [[nodiscard]] core::Result<Picture> container(int piece);
  /// The assembled container standing as poured (up = the silicone pour direction): red arrow into
  /// the funnel, orange arrow for the tilt, air pockets as dots.
  [[nodiscard]] core::Result<Picture> silicone_pour(int piece);
  /// Shell `piece` with its cured silicone piece and the metamold pulled out (green arrow),
  /// slits as yellow dots.
  [[nodiscard]] core::Result<Picture> silicone_demold(int piece);
  /// The two shell halves with their silicone pieces closing onto each other (green arrows).
  [[nodiscard]] core::Result<Picture> composite_assembly();
  /// The composite mold standing as poured (up = the resin direction): red arrow into the sprue,
  /// orange arrow for the tilt, vents (blue) and remaining air pockets (magenta).
  [[nodiscard]] core::Result<Picture> resin_pour();
  /// The opened mold: shells lifted off, silicone pieces peeled apart, the cast in the middle.
  [[nodiscard]] core::Result<Picture> cast_demold();

  /// Time spent reading meshes so far, s.
  double read_s() const { return read_s_; }

 private:
  /// A mesh of the plan folder by file name, read once (assembly.ply with its face colours).
  core::Result<const core::ColouredMesh*> mesh(const std::filesystem::path& path);
  core::Result<const core::ColouredMesh*> part_mesh(const std::string& part_name);
  /// container() and silicone_demold(): the shell with its opening up, the metamold above it.
  core::Result<Picture> stacked(int piece, bool demold);
  /// The red pour arrow into `inlet`, and beside it the upright (grey) and tilted (orange) "up".
  void pour_arrows(const Pour& pour, const core::Vec3& inlet, const core::BBox& scene_box,
                   const core::Vec3& view, std::vector<core::Arrow>& arrows) const;
  core::Result<Picture> finish(std::string file, std::string alt, std::vector<core::RenderMesh> meshes,
                               std::vector<core::Arrow> arrows, std::vector<core::Marker> markers,
                               const core::Vec3& up, const core::Vec3& view);

  const SheetData& data_;
  int width_;
  std::map<std::string, core::ColouredMesh> cache_;
  std::map<std::string, core::ColouredMesh> model_frame_;  // parts by name, assembled (model frame)
  std::map<std::string, core::Mesh> moved_;                // translated or rotated copies, by key
  double read_s_ = 0;
};

}  // namespace moldcell::fabrication::sheet
